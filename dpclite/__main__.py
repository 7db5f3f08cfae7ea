"""Command-line entry: ``python -m dpclite <subcommand> ...``.

Each subcommand lives in the module that owns its concept; that module defines
``add_arguments(parser)`` and ``main(args) -> int``. Modules are imported only when
their subcommand runs, so ``--help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# name -> (module, one-line help)
SUBCOMMANDS = {
    "course": ("dpclite.course", "execute every notebook headless, in order, into build/"),
    "subsample": ("dpclite.subsample", "write a subsampled KITTI dataset with a resized-image cache"),
    "evaluate": ("dpclite.evaluate", "score an estimated trajectory against ground truth (m-ATE, c-ATE, segment errors, RPE)"),
    "simulate": ("dpclite.sim", "generate the synthetic KITTI-like stereo dataset"),
    "distort": ("dpclite.distortion", "write a radially distorted copy of a dataset (eq. 29)"),
    "vo": ("dpclite.vo", "run sparse stereo visual odometry on a sequence"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m dpclite", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="SUBCOMMAND")
    for name, (module_name, help_text) in SUBCOMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.set_defaults(_module=module_name)
        if name in sys.argv[1:2]:  # import only the module whose subcommand runs
            importlib.import_module(module_name).add_arguments(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    if argv is not None:
        sys.argv = [sys.argv[0], *argv]
    parser = build_parser()
    args = parser.parse_args()
    if args.command is None:
        parser.print_help()
        return 2
    module = importlib.import_module(args._module)
    return int(module.main(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
