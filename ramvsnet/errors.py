"""The one exception type for user mistakes.

Anything a user can get wrong (a malformed file, an impossible option) raises :class:`InputError`. The command line
catches it, prints its single line and exits with status 2, without a traceback. Programming errors keep raising the
usual Python exceptions.
"""

from __future__ import annotations

from pathlib import Path


class InputError(Exception):
    """A user mistake, reported as one line: ``<file>: <field>: <what is wrong>``.

    Args:
        source: the file (or option, e.g. ``"--views"``) the problem is in.
        field: the field inside it (``"extrinsic"``, ``"DEPTH_MIN"``, ``"line 3"``); empty when the whole source
            is wrong.
        message: what is wrong, in words a user can act on.
    """

    def __init__(self, source: str | Path, field: str, message: str) -> None:
        self.source = str(source)
        self.field = field
        self.message = message
        parts = [self.source] + ([field] if field else []) + [message]
        super().__init__(": ".join(parts))
