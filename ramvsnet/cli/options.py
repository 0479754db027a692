"""Options that several commands share, spelled and explained the same everywhere."""

from __future__ import annotations

import argparse

__all__ = ["add_quiet_flag"]


def add_quiet_flag(parser: argparse.ArgumentParser) -> None:
    """``--quiet``: no progress bar (``args.quiet``). ``--no-progress``, its earlier name, still works (hidden)."""
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--no-progress", dest="quiet", action="store_true", help=argparse.SUPPRESS)
