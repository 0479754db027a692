"""Options that several commands share, spelled and explained the same everywhere."""

from __future__ import annotations

import argparse
import re

__all__ = ["NEGATIVE_NUMBER", "accept_negative_numbers", "add_quiet_flag"]

#: A negative number as a token: ``-3``, ``-0.5``, ``-.5``, ``-6.4e2``, ``-1E-3``. argparse's own pattern lacks the
#: exponent, so it reads ``-6.4e2`` as an unknown option ("expected 4 arguments" for ``--ground-plane 0 0 1 -6.4e2``).
NEGATIVE_NUMBER = re.compile(r"^-(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?$")


def add_quiet_flag(parser: argparse.ArgumentParser) -> None:
    """``--quiet``: no progress bar (``args.quiet``). ``--no-progress``, its earlier name, still works (hidden)."""
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--no-progress", dest="quiet", action="store_true", help=argparse.SUPPRESS)


def accept_negative_numbers(parser: argparse.ArgumentParser) -> None:
    """Let ``parser`` read every negative number, scientific notation included, as a value rather than an option.

    argparse decides whether a token that starts with ``-`` is an option with its ``_negative_number_matcher``; this
    widens it to :data:`NEGATIVE_NUMBER` (valid only for a parser with no option that looks like a negative number,
    which none of ours has).
    """
    parser._negative_number_matcher = NEGATIVE_NUMBER
