"""Training: dataclass configs and presets, the schedule, exact-resume checkpoints, DDP and the loop."""

from ramvsnet.training.config import TrainConfig, apply_overrides
from ramvsnet.training.loop import StepRecord, TrainRequest, TrainResult, train
from ramvsnet.training.presets import PRESETS, Preset, build_model_config, get_preset

__all__ = ["PRESETS", "Preset", "StepRecord", "TrainConfig", "TrainRequest", "TrainResult", "apply_overrides",
           "build_model_config", "get_preset", "train"]
