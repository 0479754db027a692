"""Inference over scene folders: run folders (docs/FOLDERS.md) and the runner that writes them.

:func:`write_run` (with :class:`ForeignView` and :class:`ForeignStage`, :mod:`ramvsnet.inference.foreign_run`)
writes a run folder from another network's arrays, for ``ramvsnet view``, ``record`` and ``fuse``. The names are
imported on first use, so ``import ramvsnet.inference.run_folder`` stays light.
"""

from __future__ import annotations

from typing import Any

__all__ = ["ForeignStage", "ForeignView", "write_run"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        from ramvsnet.inference import foreign_run

        return getattr(foreign_run, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
