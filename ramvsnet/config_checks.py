"""Type checks of the pipeline's config dataclasses, from the fields' declared types.

The command line converts every option to its type before it builds a config; a library user building one directly
may pass ``"5"``, ``None`` or ``2.5`` where an integer is declared. :func:`check_field_types` refuses such a value
with :class:`~ramvsnet.errors.InputError` naming its option, before the config's own range checks run on it.

The declared types checked (each optionally ``| None``): ``int`` (a real integer, bools refused), ``float`` (any
real number, bools refused; NaN and infinities are left to the range checks), ``bool``, ``str``, ``Path`` (a str or
an ``os.PathLike``) and tuples of one element type, ``tuple[int, ...]``, ``tuple[float, float, float]`` (a list, a
tuple or a 1-D array of such elements, never a str; the length is left to the config). Fields of any other type
(a ``Literal``, a union of several types, a dict) are left to the config.
"""

from __future__ import annotations

import dataclasses
import numbers
import os
import sys
import types
import typing
from collections.abc import Collection, Iterator, Mapping
from pathlib import Path

from ramvsnet.errors import InputError

__all__ = ["check_field_types", "check_value", "field_types", "shown"]

#: The longest repr of a wrong value an error shows.
_SHOWN_CHARS = 40


def shown(value: object) -> str:
    """``repr(value)``, cut to :data:`_SHOWN_CHARS` characters."""
    text = repr(value)
    return text if len(text) <= _SHOWN_CHARS else text[:_SHOWN_CHARS - 3] + "..."


def _own_annotations(cls: type) -> Iterator[tuple[type, str, object]]:
    """(defining class, field name, annotation) of every annotation in ``cls``'s MRO, base classes first."""
    for klass in reversed(cls.__mro__):
        for name, annotation in klass.__dict__.get("__annotations__", {}).items():
            yield klass, name, annotation


def _resolved(klass: type, name: str, annotation: object) -> object | None:
    """The annotation ``name: annotation`` of ``klass`` evaluated in its module, or None where it names something
    that module imports only for type checkers."""
    module = sys.modules.get(klass.__module__)
    holder = types.SimpleNamespace(__annotations__={name: annotation})
    try:
        return typing.get_type_hints(holder, vars(module) if module is not None else {})[name]
    except (NameError, TypeError):
        return None


def field_types(config: object) -> dict[str, object]:
    """The declared type of each dataclass field of ``config`` (a subclass's annotation overriding its base's);
    fields whose type cannot be evaluated at run time are left out."""
    names = {field.name for field in dataclasses.fields(config)}  # type: ignore[arg-type]
    hints: dict[str, object] = {}
    for klass, name, annotation in _own_annotations(type(config)):
        if name in names:
            hint = _resolved(klass, name, annotation)
            if hint is not None:
                hints[name] = hint
            else:
                hints.pop(name, None)
    return hints


def _optional(hint: object) -> tuple[object, bool]:
    """(the type, whether None is allowed) of ``hint``: ``X | None`` → (X, True); a union of several other types is
    returned whole."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        args = [arg for arg in typing.get_args(hint) if arg is not type(None)]
        allows_none = len(args) < len(typing.get_args(hint))
        return (args[0] if len(args) == 1 else hint), allows_none
    return hint, False


def _element_type(hint: object) -> type | None:
    """The element type of a one-element-type tuple hint (``tuple[int, ...]``, ``tuple[float, float]``), else
    None."""
    if typing.get_origin(hint) is not tuple:
        return None
    kinds = {arg for arg in typing.get_args(hint) if arg is not Ellipsis}
    return next(iter(kinds)) if len(kinds) == 1 else None


def _is_integer(value: object) -> bool:
    """A real integer (``int``, ``numpy.int64``), not a bool."""
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _is_number(value: object) -> bool:
    """A real number (``int``, ``float``, ``numpy.float32``), not a bool."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _is_sequence(value: object) -> bool:
    """A list, a tuple or a 1-D array (never a str)."""
    return isinstance(value, (list, tuple)) or getattr(value, "ndim", None) == 1


def _scalar_problem(value: object, kind: object) -> str | None:
    """Why ``value`` is not a ``kind`` (int, float, bool, str or Path), or None when it is one; None too for any
    other ``kind`` (not checked here)."""
    if kind is int:
        wrong, expected = not _is_integer(value), "an integer"
    elif kind is float:
        wrong, expected = not _is_number(value), "a number"
    elif kind is bool:
        wrong, expected = not isinstance(value, bool), "True or False"
    elif kind is str:
        wrong, expected = not isinstance(value, str), "a string"
    elif kind is Path:
        wrong, expected = not isinstance(value, (str, os.PathLike)), "a path (a str or os.PathLike)"
    else:
        return None
    return f"must be {expected}, got {shown(value)}" if wrong else None


def _sequence_problem(value: object, element: type) -> str | None:
    """Why ``value`` is not a sequence of ``element`` (int or float), or None when it is one."""
    expected = f"must be a list or tuple of {'integers' if element is int else 'numbers'}"
    if not _is_sequence(value):
        return f"{expected}, got {shown(value)}"
    for item in value:  # type: ignore[attr-defined]
        if _scalar_problem(item, element) is not None:
            return f"{expected}, got {shown(item)} in {shown(value)}"
    return None


def check_value(value: object, hint: object, option: str) -> None:
    """Refuse ``value`` unless it is of the declared type ``hint`` (see the module's docstring for the types
    checked; any other type passes).

    Args:
        value: the value given.
        hint: the field's declared type, evaluated (``int``, ``float | None``, ``tuple[int, ...]``, ...).
        option: the option (or field) the error names.

    Raises:
        InputError: ``<option>: must be ..., got <value>``.
    """
    kind, allows_none = _optional(hint)
    if value is None and allows_none:
        return
    element = _element_type(kind)
    problem = _sequence_problem(value, element) if element in (int, float) else _scalar_problem(value, kind)
    if problem is not None:
        raise InputError(option, "", problem)


def check_field_types(config: object, options: Mapping[str, str], skip: Collection[str] = ()) -> None:
    """Refuse a field of the dataclass ``config`` whose value is not of its declared type.

    Args:
        config: a dataclass instance (called from its ``__post_init__``, before the range checks).
        options: field name → the option its errors name (``"num_views"`` → ``"--views"``); a field not in it is
            named by its field name.
        skip: fields the config checks itself (a broader type, its own checker and message).

    Raises:
        InputError: naming the option of the first field (in declaration order) with a value of the wrong type.
    """
    for name, hint in field_types(config).items():
        if name not in skip:
            check_value(getattr(config, name), hint, options.get(name, name))
