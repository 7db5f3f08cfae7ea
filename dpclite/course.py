"""``python -m dpclite course``: run the whole course headless, one fresh kernel per notebook.

Executed notebooks are written to ``--out`` (default ``build/``); one status line and the
wall time are printed per notebook, and the exit code is non-zero if any notebook failed.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

from dpclite.paths import SCALES, repo_root, set_world_seed


def notebook_paths(folder: Path | None = None) -> list[Path]:
    """The course's notebooks in chapter order (file names start with the chapter number)."""
    folder = folder or repo_root() / "notebooks"
    paths = sorted(folder.glob("[0-9][0-9]_*.ipynb"))
    if not paths:
        raise FileNotFoundError(f"no chapter notebooks (NN_*.ipynb) found in {folder}")
    return paths


def run_notebook(path: Path, out_dir: Path, timeout: int) -> tuple[bool, float, str]:
    """Execute one notebook in a fresh kernel; write it (with outputs) to ``out_dir``."""
    import nbformat
    from nbclient import NotebookClient
    from nbclient.exceptions import CellExecutionError
    from traitlets.config import Config

    nb = nbformat.read(path, as_version=4)
    start = time.perf_counter()
    ok, message = True, ""
    # The kernel talks over local IPC sockets, not TCP (ipykernel warns about plain TCP);
    # their path must be absolute, since the kernel runs in the notebook's folder.
    sockets = tempfile.TemporaryDirectory(prefix="dpclite-kernel-")
    config = Config({"KernelManager": {"transport": "ipc", "ip": str(Path(sockets.name) / "kernel")}})
    client = NotebookClient(nb, timeout=timeout, kernel_name="python3", config=config,
                            resources={"metadata": {"path": str(path.parent)}})
    try:
        client.execute()
    except CellExecutionError as exc:
        ok = False
        message = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
    except Exception as exc:  # kernel death, timeout: report and go on with the next chapter
        ok = False
        message = f"{type(exc).__name__}: {exc}"
    finally:
        sockets.cleanup()
    elapsed = time.perf_counter() - start
    nbformat.write(nb, out_dir / path.name)
    return ok, elapsed, message


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, default=Path("build"),
                        help="folder for the executed notebooks (default: build/)")
    parser.add_argument("--scale", choices=SCALES, default=None,
                        help="budget: small (default, minutes) or full (paper scale); sets DPCLITE_SCALE")
    parser.add_argument("--world-seed", type=int, default=None, metavar="N",
                        help="run the course on another synthetic world of the same kind (its seed; default: the "
                             "course's own); sets DPCLITE_WORLD_SEED")
    parser.add_argument("--only", nargs="*", default=None, metavar="NN",
                        help="run only the chapters whose numbers are given (e.g. --only 01 03)")
    parser.add_argument("--timeout", type=int, default=1800, help="per-cell timeout in seconds")


def main(args: argparse.Namespace) -> int:
    if args.scale:
        os.environ["DPCLITE_SCALE"] = args.scale  # inherited by each kernel
    set_world_seed(getattr(args, "world_seed", None))  # inherited by each kernel too
    args.out.mkdir(parents=True, exist_ok=True)
    paths = notebook_paths()
    if args.only is not None:
        known = {p.name[:2]: p for p in paths}
        wanted = [n.zfill(2) for n in args.only]
        unknown = [n for n in wanted if n not in known]
        if unknown or not wanted:
            raise ValueError(f"--only {' '.join(args.only)}: no chapter {', '.join(unknown) or '(none given)'}; "
                             f"the chapters are {' '.join(known)}")
        paths = [p for p in paths if p.name[:2] in set(wanted)]
    failures = 0
    total = time.perf_counter()
    for path in paths:
        print(f"running  {path.name} ...", flush=True)
        ok, elapsed, message = run_notebook(path, args.out, args.timeout)
        status = "ok    " if ok else "FAILED"
        print(f"{status}   {path.name:40s} {elapsed:7.1f} s" + (f"   {message}" if message else ""), flush=True)
        failures += not ok
    print(f"{len(paths) - failures}/{len(paths)} notebooks ran, executed copies in {args.out}/ "
          f"({time.perf_counter() - total:.0f} s)")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main(argparse.Namespace(out=Path("build"), scale=None, world_seed=None, only=None, timeout=1800)))
