"""A call counter for tests: wrap an attribute so that each call is recorded and then passed on."""

from __future__ import annotations

from typing import Any

import pytest


def count_calls(monkeypatch: pytest.MonkeyPatch, owner: Any, name: str) -> list[Any]:
    """Replaces ``owner.name`` (for the test) by a wrapper that appends each call's return value to the returned
    list and returns it."""
    real = getattr(owner, name)
    calls: list[Any] = []

    def counting(*args: Any, **kwargs: Any) -> Any:
        result = real(*args, **kwargs)
        calls.append(result)
        return result

    monkeypatch.setattr(owner, name, counting)
    return calls
