"""argparse types the subcommands share."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")


def comma_separated(convert: Callable[[str], T], what: str) -> Callable[[str], tuple[T, ...]]:
    """A type for ``--opt 1,2,3``: the items converted, empty items skipped; a clear error
    naming ``what`` was expected otherwise."""

    def parse(text: str) -> tuple[T, ...]:
        try:
            return tuple(convert(x) for x in text.split(",") if x)
        except ValueError:
            msg = f"expected comma-separated {what}, got {text!r}"
            raise argparse.ArgumentTypeError(msg) from None

    return parse
