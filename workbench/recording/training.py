"""``TrainingRecorder``: the training recorder, which lives in :mod:`ramvsnet.training.rerun_log` (``ramvsnet
train --rerun`` writes it; the workbench never imports the other way). Re-exported here beside the run recorder.
"""

from __future__ import annotations

from ramvsnet.training.rerun_log import TrainingRecorder, flatten_losses

__all__ = ["TrainingRecorder", "flatten_losses"]
