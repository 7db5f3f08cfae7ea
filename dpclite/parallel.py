"""Work split by sequence, side by side: one fresh Python process per task (rendering, the S-VO).

A fresh interpreter (``python -c``) rather than :mod:`multiprocessing`: a user's script that builds a
dataset needs no ``if __name__ == "__main__"`` guard (``spawn`` re-runs an unguarded script), and
nothing forks a process that already holds threads. The processes already fill the cores, so each
gets one thread for OpenMP and for OpenCV. How many run at once: :func:`dpclite.paths.workers`.
"""

from __future__ import annotations

import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor

ONE_THREAD = {"OMP_NUM_THREADS": "1", "OPENCV_FOR_THREADS_NUM": "1"}


def python_process(code: str, *args, stdin: str | None = None, what: str = "a task") -> str:
    """Run ``python -c code args...`` (one thread each for OpenMP and OpenCV) and return its
    standard output; its standard error (progress, tracebacks) goes to ours. A failure raises
    RuntimeError naming ``what``."""
    done = subprocess.run([sys.executable, "-c", code, *map(str, args)], input=stdin, stdout=subprocess.PIPE,
                          text=True, env={**os.environ, **ONE_THREAD})
    if done.returncode != 0:
        raise RuntimeError(f"{what} failed in its process (exit code {done.returncode}; its error is printed above)")
    return done.stdout


def side_by_side(fn, items, n_workers: int):
    """``fn(item)`` for every item, ``n_workers`` at a time (threads that each wait on a
    :func:`python_process`, or on OpenCV calls that release the GIL): yields the results in the
    items' order, each as soon as it and those before it are done."""
    with ThreadPoolExecutor(max(1, n_workers)) as pool:
        yield from pool.map(fn, items)
