"""The ``ramvsnet`` console script: one entry point, one module per subcommand.

Each subcommand module defines ``register(subparsers)`` which adds its parser and sets ``func`` to a callable taking
the parsed namespace and returning an exit status. User mistakes raise :class:`ramvsnet.errors.InputError`; they are
printed as one line on stderr and exit with status 2; so is, as a last line of defence, an OS error that says an
output cannot be written (read-only, no permission, no space left: :data:`DESTINATION_ERRNOS`). SIGTERM is turned
into an interrupt (:class:`Terminated`, a KeyboardInterrupt), so the writers' clean-up runs as on Ctrl-C: no
temporary folder or lock is left behind; the command exits with 143 (130 for Ctrl-C).
"""

from __future__ import annotations

import argparse
import importlib
import signal
import sys
import threading
from collections.abc import Sequence

from ramvsnet import __version__
from ramvsnet.errors import InputError
from ramvsnet.io.atomic import WRITE_ERRNOS

# Subcommand modules, in the order ``--help`` lists them. A module that is not written yet is skipped.
COMMAND_MODULES = (
    "synth",
    "sample",
    "import",
    "check",
    "train",
    "infer",
    "fuse",
    "mesh",
    "eval",
    "record",
    "view",
    "replay",
    "demo",
)


#: OS errors reported like user mistakes (one line, exit 2) when a command lets one through: the destination is at
#: fault, not the program (read-only, no permission, no space left; the writers' own set).
DESTINATION_ERRNOS = WRITE_ERRNOS


class Terminated(KeyboardInterrupt):
    """Raised in the main thread on SIGTERM, so that ``finally`` blocks and ``except BaseException`` clean-ups run."""


def _terminate(signum: int, frame: object) -> None:
    raise Terminated


class _Parser(argparse.ArgumentParser):
    """An argparse parser whose usage errors are one line and exit 2 (argparse prints usage too; keep it short)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message}\n")


def requested_command(argv: Sequence[str]) -> str | None:
    """The subcommand ``argv`` names (its first token that is not a top-level option), if it is one of ours.

    Only the top-level flags ``-v``/``-vv``/``--verbose``, ``-q``/``--quiet-messages`` and ``--version`` may precede
    it; none of them takes a value, so the first other token is the command.
    """
    for token in argv:
        if token.startswith("-"):
            if token in ("-h", "--help"):
                return None
            continue
        return token if token in COMMAND_MODULES else None
    return None


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The console script's parser: every subcommand, or with ``only`` just that one.

    Registering a subcommand imports its module, and some pull in torch or the model configs to build their help;
    ``main`` registers only the command it runs (``ramvsnet fuse`` does not import the training code), and every
    command for ``ramvsnet --help`` or an unknown command.
    """
    parser = _Parser(
        prog="ramvsnet",
        description="Region-Aware MVSNet: synthesise scenes, train, infer, fuse, mesh, evaluate and inspect.",
    )
    parser.add_argument("--version", action="version", version=f"ramvsnet {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="also print the library's info lines (-vv: debug lines)")
    parser.add_argument("-q", "--quiet-messages", action="store_true",
                        help="print errors only, no warnings and no progress bars")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in COMMAND_MODULES if only is None else (only,):
        try:
            module = importlib.import_module(f"ramvsnet.cli.{name}_command")
        except ModuleNotFoundError as error:
            if error.name == f"ramvsnet.cli.{name}_command":
                continue
            raise
        module.register(subparsers)
    return parser


def _os_error_line(error: OSError) -> str:
    """``<file>: <reason>`` for an OS error (just the reason when it names no file)."""
    reason = error.strerror or str(error)
    return reason if error.filename is None else f"{error.filename}: {reason}"


def main(argv: Sequence[str] | None = None) -> int:
    """Run the console script on ``argv`` (``sys.argv[1:]`` by default) and return its exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(only=requested_command(argv))
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    from ramvsnet.cli.messages import configure_messages

    configure_messages(-1 if args.quiet_messages else args.verbose)
    from ramvsnet.runtime import tune_allocator

    tune_allocator()  # before any tensor work: freed tensors are reused without new page faults
    if args.quiet_messages and hasattr(args, "quiet"):
        args.quiet = True
    # a signal handler can only be set from the main thread (a command run from a worker thread keeps SIG_DFL)
    installed = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _terminate) if installed else None
    try:
        return int(args.func(args) or 0)
    except InputError as error:
        print(f"ramvsnet {args.command}: error: {error}", file=sys.stderr)
        return 2
    except OSError as error:
        if error.errno not in DESTINATION_ERRNOS:
            raise
        print(f"ramvsnet {args.command}: error: {_os_error_line(error)}", file=sys.stderr)
        return 2
    except Terminated:
        print(f"ramvsnet {args.command}: terminated", file=sys.stderr)
        return 128 + signal.SIGTERM
    except KeyboardInterrupt:
        print(f"ramvsnet {args.command}: interrupted", file=sys.stderr)
        return 130
    finally:
        if installed:
            signal.signal(signal.SIGTERM, previous if previous is not None else signal.SIG_DFL)


if __name__ == "__main__":
    sys.exit(main())
