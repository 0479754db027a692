"""Named training schedules: ``ramvsnet train --preset NAME``.

A preset is a :class:`TrainConfig` plus overrides of the model architecture (applied on top of
``ModelConfig.ramvsnet()`` or ``ModelConfig.casmvsnet()``, whichever ``--model`` names).

============== ====================================================================================================
``dtu``        the paper's DTU schedule: 16 epochs, Adam lr 1e-3 halved at epochs 10, 12, 14, distance term from
               epoch 10, N = 5, 512×640 crops, batch 2, the paper's 64/32/8 planes.
``blendedmvs`` fine-tuning on BlendedMVS: 10 epochs, lr 2e-4 halved at 6 and 8, N = 10, 576×768, batch 1;
               the distance term on from the start (the model arrives trained).
``synthetic-cpu`` the CPU schedule for ``ramvsnet synth`` scenes: 128×160 crops with scale augmentation (zoom
               up to 2×, so render the scenes at 256×320), N = 3, 32/16/8 planes, batch 1, 3 epochs, lr 1e-3
               halved at epoch 2, distance term from epoch 1. The shipped weights: 24 scenes × 20 views (480
               items, 1440 steps), about an hour per model on one core of this 2-core CPU.
``tiny``       tests: 64×64 crops, N = 2, 8/4/4 planes, narrow features; a step takes a fraction of a second.
============== ====================================================================================================
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Literal

from ramvsnet.errors import InputError
from ramvsnet.models.config import ModelConfig
from ramvsnet.training.config import TrainConfig

__all__ = ["MODEL_NAMES", "PRESETS", "ModelName", "Preset", "build_model_config", "get_preset"]

ModelName = Literal["ramvsnet", "casmvsnet"]
MODEL_NAMES = ("ramvsnet", "casmvsnet")


@dataclass(frozen=True)
class Preset:
    """A training schedule and the architecture overrides that go with it.

    Attributes:
        name: the preset's name.
        train: the schedule.
        model_overrides: ``ModelConfig`` fields changed from the model's own preset.
        description: one line for ``--help``.
    """

    name: str
    train: TrainConfig
    model_overrides: dict[str, Any] = field(default_factory=dict)
    description: str = ""


PRESETS: dict[str, Preset] = {
    "dtu": Preset(
        "dtu",
        TrainConfig(epochs=16, lr=1e-3, lr_milestones=(10, 12, 14), lr_gamma=0.5, warmup_steps=500,
                    distance_start_epoch=10, num_views=5, crop_height=512, crop_width=640, batch_size=2,
                    checkpoint_every=1000),
        {},
        "the paper's DTU schedule (16 epochs, lr 1e-3 halved at 10/12/14, distance from 10, N=5, 512x640, batch 2)",
    ),
    "blendedmvs": Preset(
        "blendedmvs",
        TrainConfig(epochs=10, lr=2e-4, lr_milestones=(6, 8), lr_gamma=0.5, warmup_steps=0,
                    distance_start_epoch=0, num_views=10, crop_height=576, crop_width=768, batch_size=1,
                    checkpoint_every=1000),
        {},
        "fine-tuning on BlendedMVS (10 epochs, lr 2e-4 halved at 6/8, N=10, 576x768, batch 1)",
    ),
    "synthetic-cpu": Preset(
        "synthetic-cpu",
        TrainConfig(epochs=3, lr=1e-3, lr_milestones=(2,), lr_gamma=0.5, warmup_steps=50,
                    distance_start_epoch=1, num_views=3, crop_height=128, crop_width=160, max_zoom=2.0,
                    batch_size=1, checkpoint_every=50, amp="off"),
        {"num_hypotheses": (32, 16, 8)},
        "about an hour on a 2-core CPU on synthetic scenes (128x160 crops, zoom up to 2x, N=3, 32/16/8 planes, "
        "3 epochs)",
    ),
    "tiny": Preset(
        "tiny",
        TrainConfig(epochs=2, lr=1e-3, lr_milestones=(1,), lr_gamma=0.5, warmup_steps=2,
                    distance_start_epoch=1, num_views=2, crop_height=64, crop_width=64, batch_size=1,
                    checkpoint_every=2, amp="off"),
        {"num_hypotheses": (8, 4, 4), "feature_channels": (8, 4, 4), "unet_base_channels": 4},
        "for tests: seconds (64x64, N=2, 8/4/4 planes, narrow features)",
    ),
}


def get_preset(name: str) -> Preset:
    """The preset called ``name``; InputError listing the valid names otherwise."""
    if name not in PRESETS:
        raise InputError("--preset", name, f"unknown preset; choose one of {', '.join(PRESETS)}")
    return PRESETS[name]


def build_model_config(model: str, preset: Preset) -> ModelConfig:
    """``ModelConfig.ramvsnet()`` or ``.casmvsnet()`` with the preset's architecture overrides."""
    if model not in MODEL_NAMES:
        raise InputError("--model", model, f"unknown model; choose one of {', '.join(MODEL_NAMES)}")
    base = ModelConfig.ramvsnet() if model == "ramvsnet" else ModelConfig.casmvsnet()
    return replace(base, **preset.model_overrides)
