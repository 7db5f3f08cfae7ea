"""Tests of dpclite.parallel and the worker count (dpclite.paths.workers)."""

from __future__ import annotations

import time

import pytest

from dpclite.parallel import python_process, side_by_side
from dpclite.paths import workers


def test_workers_reads_the_environment(monkeypatch):
    monkeypatch.setenv("DPCLITE_WORKERS", "3")
    assert workers() == 3 and workers(2) == 2 and workers(0) == 1
    monkeypatch.delenv("DPCLITE_WORKERS")
    assert 1 <= workers() <= 8
    for bad in ("0", "-1", "two"):
        monkeypatch.setenv("DPCLITE_WORKERS", bad)
        with pytest.raises(ValueError, match="DPCLITE_WORKERS"):
            workers()


def test_python_process_returns_stdout_with_one_thread_each():
    code = ("import os, sys; print(sys.argv[1], sys.argv[2], sys.stdin.read(), "
            "os.environ['OMP_NUM_THREADS'], os.environ['OPENCV_FOR_THREADS_NUM'])")
    assert python_process(code, "a", 7, stdin="in").split() == ["a", "7", "in", "1", "1"]


def test_python_process_failure_names_the_task():
    with pytest.raises(RuntimeError, match=r"rendering sequence 03 failed in its process \(exit code 3"):
        python_process("raise SystemExit(3)", what="rendering sequence 03")


def test_side_by_side_keeps_the_order_of_the_items():
    def slow_first(k):
        time.sleep(0.05 * (3 - k))
        return k * k

    assert list(side_by_side(slow_first, range(4), 4)) == [0, 1, 4, 9]
    with pytest.raises(ZeroDivisionError):
        list(side_by_side(lambda k: 1 / k, [1, 0], 2))
