"""Command-line entry: ``python -m dpclite <subcommand> ...``.

Each subcommand lives in the module that owns its concept; that module defines
``add_arguments(parser)`` and ``main(args) -> int``. Modules are imported only when
their subcommand runs, so ``--help`` stays fast and numpy-only commands never load torch.
Bad input (``ValueError``/``OSError`` naming the file or argument) ends in one line on
stderr and exit code 2 (``dpclite.cli``); ``DPCLITE_DEBUG=1`` shows the traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from dpclite.cli import EXIT_BAD_INPUT

# name -> (module, one-line help)
SUBCOMMANDS = {
    "course": ("dpclite.course", "execute every notebook headless, in order, into build/"),
    "subsample": ("dpclite.datasets.subsample", "write a subsampled KITTI dataset with a resized-image cache"),
    "evaluate": ("dpclite.evaluation.evaluate", "score an estimated trajectory against ground truth (m-ATE, c-ATE, segment errors, RPE)"),
    "simulate": ("dpclite.datasets.sim", "generate the synthetic KITTI-like stereo dataset"),
    "distort": ("dpclite.datasets.distortion", "write a radially distorted copy of a dataset (eq. 29)"),
    "vo": ("dpclite.odometry.vo", "run sparse stereo visual odometry on a sequence"),
    "train": ("dpclite.learning.train", "train a corrector (DPC-Net, or the blind constant/linear ones) on sequences"),
    "correct": ("dpclite.learning.correct", "correct a sequence's S-VO with a trained corrector"),
    "headroom": ("dpclite.evaluation.headroom", "the most a blind correction fitted on a drive's own windows could remove of its error"),
    "decompose": ("dpclite.evaluation.decompose", "per drive, the share of a VO's segment errors a constant, a linear correction (fitted on the other drives) and repairing its worst 1 % of motions remove"),
    "paper": ("dpclite.paper", "the paper's experiments in one command: Tables I-II and figures 5-7 into results/"),
}


class _Parser(argparse.ArgumentParser):
    """argparse, with its errors as one line (the usage is one ``--help`` away)."""

    def error(self, message):
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message} (see --help)\n")


def build_parser(argv: list[str]) -> argparse.ArgumentParser:
    """The parser; only the module of the subcommand named in ``argv[0]`` is imported."""
    parser = _Parser(prog="python -m dpclite", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="SUBCOMMAND")
    for name, (module_name, help_text) in SUBCOMMANDS.items():
        # argparse %-formats help strings (not descriptions): a percent sign is written twice there
        p = sub.add_parser(name, help=help_text.replace("%", "%%"), description=help_text)
        p.set_defaults(_module=module_name)
        if argv[:1] == [name]:
            importlib.import_module(module_name).add_arguments(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(argv)
    try:
        args = parser.parse_args(argv)
    except SystemExit as done:  # --help (0) or a bad argument (2): a code, not an exception
        return int(done.code or 0)
    if args.command is None:
        parser.print_help()
        return EXIT_BAD_INPUT
    module = importlib.import_module(args._module)
    try:
        return int(module.main(args) or 0)
    except (ValueError, OSError) as err:
        if os.environ.get("DPCLITE_DEBUG"):
            raise
        message = " ".join(str(err).split()) or type(err).__name__
        print(f"dpclite {args.command}: error: {message}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
