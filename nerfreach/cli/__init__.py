"""The ``nerfreach`` command: capture, poses, train, extract, hull, simulate, evaluate, demo, arm.

Each subcommand has an ``add_<command>`` function that declares its options (in
:mod:`nerfreach.cli.objects` for the object pipeline, :mod:`nerfreach.cli.navigation` for the
runs) and a ``_run_<command>`` that calls one function of the package. Choices and defaults
are read from the package (its data files, tuples, constants and signatures) in light
modules only, so that ``nerfreach --help`` stays fast; the heavy imports happen in the run
functions. User mistakes (``NerfreachError``) print one line and exit with status 2; nothing
already written is touched.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from nerfreach.cli.arm import add_arm
from nerfreach.cli.navigation import add_demo, add_evaluate, add_simulate
from nerfreach.cli.objects import add_capture, add_extract, add_hull, add_poses, add_train
from nerfreach.errors import NerfreachError

__all__ = ["build_parser", "main"]

SUBCOMMANDS = (
    add_capture,
    add_poses,
    add_train,
    add_extract,
    add_hull,
    add_simulate,
    add_evaluate,
    add_demo,
    add_arm,
)
"""The subcommands' ``add_*`` functions, in the order ``--help`` lists them."""


def build_parser() -> argparse.ArgumentParser:
    """Returns the argument parser of the ``nerfreach`` command."""
    parser = argparse.ArgumentParser(
        prog="nerfreach",
        description=(
            "Safe navigation among objects learned by neural radiance fields: capture views of "
            "a mesh, train a radiance field, extract a convex hull, and simulate a "
            "reachable-set MPC in a Drake diagram."
        ),
    )
    subcommands = parser.add_subparsers(dest="command", metavar="COMMAND")
    for add in SUBCOMMANDS:
        add(subcommands)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``nerfreach`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not hasattr(args, "run"):
        parser.print_help()
        return 0
    try:
        return args.run(args)
    except NerfreachError as error:
        print(f"nerfreach {args.command}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"nerfreach {args.command}: interrupted", file=sys.stderr)
        return 130
