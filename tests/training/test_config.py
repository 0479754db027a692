from __future__ import annotations

import pytest

from ramvsnet.errors import InputError
from ramvsnet.models.config import ModelConfig
from ramvsnet.training.config import TrainConfig, apply_overrides, config_from_json, config_to_json


def test_overrides_reach_every_section_with_types_checked():
    train, model = apply_overrides(TrainConfig(), ModelConfig.ramvsnet(),
                                   ["lr=5e-4", "lr_milestones=[4, 6]", "loss.distance_weight=0.2",
                                    "model.num_hypotheses=[16, 8, 4]", "amp=off"])
    assert train.lr == 5e-4 and train.lr_milestones == (4, 6) and train.amp == "off"
    assert train.loss.distance_weight == 0.2
    assert model.num_hypotheses == (16, 8, 4)


@pytest.mark.parametrize("item", ["nope=1", "loss.nope=1", "model.nope=1", "epochs=two", "amp=fp8",
                                  "crop_height=100", "lr", "min_views=1", "min_views=6",
                                  "min_views=true"])
def test_bad_overrides_raise_input_error_naming_set(item):
    with pytest.raises(InputError) as info:
        apply_overrides(TrainConfig(), ModelConfig.ramvsnet(), [item])
    assert info.value.source == "--set"
    assert "\n" not in str(info.value)


@pytest.mark.parametrize(("item", "field", "expects"), [
    ("model.adaptive_normalization=bogus", "model.adaptive_normalization",
     "expects one of 'views', 'weights', 'weights_floor', got 'bogus'"),
    ("model.aggregation=7", "model.aggregation", "expects one of 'variance', 'adaptive' or a list, got 7"),
    ("loss.distance_weight=x", "loss.distance_weight", "expects float, got 'x'"),
    ("amp=fp8", "amp", "expects one of 'auto', 'bf16', 'fp16', 'off', got 'fp8'"),
])
def test_a_bad_value_names_the_key_as_typed_and_what_it_expects(item, field, expects):
    with pytest.raises(InputError) as info:
        apply_overrides(TrainConfig(), ModelConfig.ramvsnet(), [item])
    assert info.value.source == "--set" and info.value.field == field
    assert expects in str(info.value)


def test_json_round_trip():
    config = TrainConfig(lr_milestones=(1, 2), seed=7, min_views=2)
    assert config_from_json(config_to_json(config)) == config
