"""Parsing a JSON object held in a string (configs and cards stored in checkpoints and weights files)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from ramvsnet.errors import InputError

__all__ = ["parse_json_object"]


def parse_json_object(text: str, source: str | Path, field: str = "config") -> dict[str, Any]:
    """``json.loads(text)`` when it is an object; InputError(source, field) when it is not JSON or not an object."""
    try:
        data = json.loads(text)
    except (json.JSONDecodeError, TypeError) as exc:
        raise InputError(source, field, f"is not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise InputError(source, field, "must be a JSON object")
    return data
