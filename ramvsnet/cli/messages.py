"""What the library says while a command runs: its ``logging`` records, printed one line each on stderr.

The library never prints: it logs to the ``ramvsnet`` and ``workbench`` loggers (``logging.getLogger(__name__)``).
The command line shows warnings as ``warning: <message>``; ``ramvsnet -v COMMAND`` adds the library's info lines
(which weights, which planes, how long a step took), ``-vv`` its debug lines, and ``ramvsnet -q COMMAND`` keeps only
errors (and turns progress bars off). Python warnings of other packages are shortened to one line the same way.
"""

from __future__ import annotations

import logging
import sys
import warnings

__all__ = ["LOGGERS", "configure_messages"]

#: The loggers of this project's packages.
LOGGERS = ("ramvsnet", "workbench")
_PREFIX = {logging.DEBUG: "debug: ", logging.INFO: "", logging.WARNING: "warning: "}


class _StderrHandler(logging.Handler):
    """One line per record on the *current* ``sys.stderr`` (so redirections made after set-up are honoured)."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            prefix = _PREFIX.get(record.levelno, "error: ")
            print(f"{prefix}{record.getMessage()}", file=sys.stderr)
        except Exception:  # never let a message break the command
            self.handleError(record)


def configure_messages(verbosity: int) -> None:
    """Route the project's log records to stderr at the level ``verbosity`` asks for.

    Args:
        verbosity: −1 errors only (``-q``), 0 warnings (default), 1 info (``-v``), 2 or more debug (``-vv``).
    """
    level = {-1: logging.ERROR, 0: logging.WARNING, 1: logging.INFO}.get(verbosity, logging.DEBUG)
    for name in LOGGERS:
        logger = logging.getLogger(name)
        for handler in [h for h in logger.handlers if isinstance(h, _StderrHandler)]:
            logger.removeHandler(handler)
        logger.addHandler(_StderrHandler())
        logger.setLevel(level)
        logger.propagate = False
    warnings.formatwarning = lambda message, *args, **kwargs: f"warning: {message}\n"  # type: ignore[assignment]
    if verbosity < 0:
        warnings.simplefilter("ignore")
