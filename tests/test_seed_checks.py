"""benchmarks/seed_checks.py: a chapter's copy with its asserts recorded and its training seed set."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import nbformat

from dpclite import experiment

_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "seed_checks.py"
_spec = importlib.util.spec_from_file_location("seed_checks", _PATH)
seed_checks = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(seed_checks)


def _notebook(*sources):
    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_markdown_cell("# title")] + [nbformat.v4.new_code_cell(s) for s in sources]
    for i, cell in enumerate(nb.cells):
        cell.id = f"c{i}"
    return json.loads(nbformat.writes(nb))


def test_recorded_notebook_runs_every_check_and_seeds_training(tmp_path):
    nb = _notebook("x = 1\nassert x == 2, 'never raised'\nfor i in range(2):\n    assert i < 5",
                   "cfg = experiment.train_config('dpcnet', camera='gray')\nassert cfg.seed == 0",
                   "%matplotlib inline\nassert False")
    dump = tmp_path / "checks.json"
    out = seed_checks.recorded_notebook(nb, 3, dump)
    nbformat.validate(nbformat.reads(json.dumps(out), as_version=4))
    assert [c["id"] for c in out["cells"]] == ["seed-checks-patch", "c0", "c1", "c2", "c3", "seed-checks-dump"]
    assert out["cells"][4]["source"] == "%matplotlib inline\nassert False"  # not plain Python: left as it is
    assert "".join(nb["cells"][1]["source"]) == "x = 1\nassert x == 2, 'never raised'\nfor i in range(2):\n    assert i < 5"
    namespace = {"experiment": experiment}
    original = experiment.train_config
    try:
        for cell in out["cells"]:
            if cell["cell_type"] == "code" and not cell["source"].startswith("%"):
                exec(cell["source"], namespace)  # no assert raises
    finally:
        experiment.train_config = original
    assert json.loads(dump.read_text()) == [[False, "c1: x == 2"], [True, "c1: i < 5"], [True, "c1: i < 5"],
                                            [False, "c2: cfg.seed == 0"]]  # trained with seed 3


def test_outcome_table_aligns_repeated_checks_and_counts_failures():
    lines = seed_checks.outcome_table({0: [[True, "a"], [True, "b"], [True, "b"]],
                                       1: [[True, "a"], [True, "b"], [False, "b"]],
                                       2: [[True, "a"], [True, "b"]]})
    assert lines[0].split() == ["seed", "0", "seed", "1", "seed", "2", "check"]
    assert [ln.split()[:3] for ln in lines[1:4]] == [["ok", "ok", "ok"], ["ok", "ok", "ok"], ["ok", "NO", "--"]]
    assert lines[-1] == "3 checks, 1 failed for at least one seed"


def test_outcome_table_lists_a_check_the_first_seed_never_ran_once():
    """A check reached only by later seeds (a branch the first seed skipped) is one line, not one per seed."""
    lines = seed_checks.outcome_table({0: [[True, "a"]], 1: [[True, "a"], [False, "late"]],
                                       2: [[True, "a"], [True, "late"]]})
    assert [ln.split()[:3] for ln in lines[1:-1]] == [["ok", "ok", "ok"], ["--", "NO", "ok"]]
    assert lines[-1] == "2 checks, 1 failed for at least one seed"
