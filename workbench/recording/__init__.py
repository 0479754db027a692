"""Rerun recordings of ramvsnet runs: per-view, per-stage volumes and maps, the world, training losses.

- :func:`record_run` (``ramvsnet record RUN --out FILE.rrd``): a run folder → one .rrd with its default blueprint.
- :class:`TrainingRecorder`: the trainer's loss curves on the ``step`` timeline.
- :mod:`workbench.recording.layout`: the entity paths and timelines (docs/RECORDING.md).
- :mod:`workbench.recording.reader`: checks and summaries of .rrd files (replay, tests).

The names below are imported on first use, so that ``workbench.recording.reader`` (used by replay) loads without
torch.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = ["APPLICATION_ID", "RecordConfig", "RecordSummary", "TrainingRecorder", "flatten_losses", "record_run"]

_HOMES = {"APPLICATION_ID": "layout", "RecordConfig": "recorder", "RecordSummary": "recorder",
          "record_run": "recorder", "TrainingRecorder": "training", "flatten_losses": "training"}


def __getattr__(name: str) -> Any:
    if name in _HOMES:
        return getattr(importlib.import_module(f"workbench.recording.{_HOMES[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
