"""Which of a chapter's checks hold for other training seeds: run the notebook once per seed with
every ``assert`` recorded instead of raised, and print a table of the outcomes.

A network's numbers depend on its training seed (and on the CPU's floating-point rounding, which
moves training the same way), so a chapter should assert of its networks only what holds across
seeds. This script is how chapters 7 and 9 were checked (README, "One training run is one draw").
Each seed is a full run of the chapter: every network of that seed is trained (and cached under
``data/models/``, keyed on its seed, so a rerun is fast).

The copy of the notebook differs from the chapter in two ways only: ``dpclite.experiment.train_config``
defaults to the given seed, and each ``assert test, msg`` becomes ``_check(test, "cell: test")``.
The blind correctors are fitted by least squares, so the seed does not change them.

    python benchmarks/seed_checks.py notebooks/07_dpc_net.ipynb [--seeds 0 1 2] [--out DIR]

``--world-seeds 2018 3 11`` runs the chapter once per synthetic world instead (``DPCLITE_WORLD_SEED``,
as ``python -m dpclite course --world-seed N``), with the first training seed of ``--seeds``: which
checks hold on worlds other than the course's own.
"""

from __future__ import annotations

import argparse
import ast
import json
import os
import sys
import tempfile
from pathlib import Path

PATCH = '''# added by benchmarks/seed_checks.py: training seed {seed}, every assert recorded
from dpclite import experiment as _experiment

_CHECKS = []
_train_config = _experiment.train_config


def _seeded_train_config(*args, **kwargs):
    kwargs.setdefault("seed", {seed})
    return _train_config(*args, **kwargs)


def _check(ok, what):
    _CHECKS.append([bool(ok), what])
    if not ok:
        print("check failed:", what)


_experiment.train_config = _seeded_train_config
'''


class _RecordAsserts(ast.NodeTransformer):
    """``assert test, msg`` -> ``_check(test, "<cell>: <test>")`` (the message is dropped)."""

    def __init__(self, cell: str):
        self.cell = cell

    def visit_Assert(self, node: ast.Assert) -> ast.Expr:
        call = ast.Call(ast.Name("_check", ast.Load()), [node.test, ast.Constant(f"{self.cell}: {ast.unparse(node.test)}")], [])
        return ast.copy_location(ast.Expr(call), node)


def recorded_source(source: str, cell: str) -> str:
    """A code cell's source with its asserts recorded; unchanged if it is not plain Python (magics)."""
    try:
        tree = ast.parse(source)
    except SyntaxError:
        return source
    return ast.unparse(ast.fix_missing_locations(_RecordAsserts(cell).visit(tree)))


def recorded_notebook(nb: dict, seed: int, dump: Path) -> dict:
    """A copy of notebook ``nb`` (nbformat 4 JSON) for ``seed`` that writes its checks to ``dump``."""
    code = lambda cid, source: dict(cell_type="code", id=cid, metadata={}, execution_count=None, outputs=[],  # noqa: E731
                                    source=source)
    cells = [code("seed-checks-patch", PATCH.format(seed=int(seed)))]
    for i, cell in enumerate(nb["cells"]):
        if cell["cell_type"] == "code":
            cell = dict(cell, outputs=[], execution_count=None,
                        source=recorded_source("".join(cell["source"]), cell.get("id", f"cell {i}")))
        cells.append(cell)
    cells.append(code("seed-checks-dump",
                      f"import json as _json\nfrom pathlib import Path as _Path\n_Path({str(dump)!r}).write_text(_json.dumps(_CHECKS))"))
    return dict(nb, cells=cells)


def outcome_table(results: dict[int, list]) -> list[str]:
    """One line per check (in the order of the first seed's run, then those only later seeds ran):
    ok / NO per seed, -- where a seed never ran it."""
    seeds = list(results)
    outcomes: dict[int, dict] = {}  # seed -> {(check text, n-th time it ran: asserts in loops): ok}
    for seed, checks in results.items():
        seen: dict[str, int] = {}
        outcomes[seed] = {}
        for ok, what in checks:
            k = seen.get(what, 0)
            seen[what] = k + 1
            outcomes[seed][(what, k)] = ok
    keys = list(dict.fromkeys(k for s in seeds for k in outcomes[s]))  # first seen first, each once
    mark = lambda v: "ok " if v else ("NO " if v is not None else "-- ")  # noqa: E731
    lines = ["  ".join(f"seed {s}" for s in seeds) + "  check"]
    for key in keys:
        lines.append("  ".join(f"{mark(outcomes[s].get(key)):<6}" for s in seeds) + f"  {key[0][:150]}")
    failing = sum(any(outcomes[s].get(k) is False for s in seeds) for k in keys)
    lines.append(f"{len(keys)} checks, {failing} failed for at least one seed")
    return lines


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("notebook", type=Path)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--out", type=Path, default=None, help="folder for the executed copies (default: a temporary one)")
    parser.add_argument("--world-seeds", type=int, nargs="+", default=None,
                        help="run once per synthetic world seed (DPCLITE_WORLD_SEED) with the first --seeds seed")
    parser.add_argument("--timeout", type=int, default=1800, help="per-cell timeout in seconds")
    args = parser.parse_args()
    if not args.notebook.is_file():
        print(f"{args.notebook}: no such notebook", file=sys.stderr)
        return 2
    from machine_info import machine_description  # benchmarks/, beside this script

    from dpclite.course import run_notebook

    print(machine_description(), flush=True)
    out = args.out or Path(tempfile.mkdtemp(prefix="dpclite-seed-checks-"))
    executed = out / "executed"
    executed.mkdir(parents=True, exist_ok=True)
    nb = json.loads(args.notebook.read_text())
    results = {}
    runs = [(seed, None) for seed in args.seeds] if args.world_seeds is None else \
        [(args.seeds[0], world) for world in args.world_seeds]
    for seed, world in runs:
        label = seed if world is None else f"w{world}"
        if world is not None:
            os.environ["DPCLITE_WORLD_SEED"] = str(world)  # inherited by the chapter's kernel
        dump = (out / f"{args.notebook.stem}-seed{label}.json").resolve()
        copy_path = out / f"{args.notebook.stem}-seed{label}.ipynb"
        copy_path.write_text(json.dumps(recorded_notebook(nb, seed, dump), indent=1))
        ran, seconds, message = run_notebook(copy_path, executed, args.timeout)
        print(f"seed {label}: {'ran' if ran else 'stopped: ' + message} in {seconds:.0f} s", flush=True)
        results[label] = json.loads(dump.read_text()) if dump.is_file() else []
    print("\n".join(outcome_table(results)))
    print(f"executed copies in {executed}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
