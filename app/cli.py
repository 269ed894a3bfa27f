"""The ``pickpoint`` command line.

Each subcommand lives in its own module with ``register(subparsers)``, which adds its parser
and sets ``func``; this module only assembles them.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence

from app import __version__
from app.commands import (
    bench,
    calibrate,
    calibration_error,
    collect,
    detect,
    detector,
    evaluate,
    replay,
    results,
    serve,
    sim,
    train,
    trial,
)

COMMANDS = (
    serve,
    sim,
    calibrate,
    collect,
    evaluate,
    calibration_error,
    train,
    trial,
    detect,
    detector,
    bench,
    results,
    replay,
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pickpoint",
        description="Multi-camera picking-point localisation and harvesting on a Franka FR3 cell.",
    )
    parser.add_argument("--version", action="version", version=f"pickpoint {__version__}")
    parser.add_argument(
        "-v", "--verbose", action="count", default=0, help="more log output (-vv for debug)"
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module in COMMANDS:
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=[logging.WARNING, logging.INFO, logging.DEBUG][min(args.verbose + 1, 2)],
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    for noisy in ("franky_sim", "trimesh", "OpenGL"):  # chatty at INFO
        logging.getLogger(noisy).setLevel(max(logging.WARNING, logging.getLogger().level))
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
