"""ModelConfig: presets, validation, JSON round trip."""

from __future__ import annotations

from dataclasses import replace

import pytest

from ramvsnet.errors import InputError
from ramvsnet.models.config import ModelConfig


def test_presets_match_the_paper():
    ra = ModelConfig.ramvsnet()
    assert ra.distance_branch and ra.fusion and ra.aggregation == "adaptive" and not ra.rfp
    assert ra.num_hypotheses == (64, 32, 8) and ra.interval_ratios == (4.0, 2.0, 1.0)
    assert ra.feature_channels == (32, 16, 8) and ra.theta == 0.1 and not ra.fusion_in_training
    cas = ModelConfig.casmvsnet()
    assert not cas.distance_branch and not cas.fusion and cas.aggregation == "variance"


@pytest.mark.parametrize("kwargs, field", [
    (dict(theta=0.0), "theta"),
    (dict(theta=1.5), "theta"),
    (dict(aggregation="mean"), "aggregation"),
    (dict(aggregation=("adaptive", "variance")), "aggregation"),
    (dict(aggregation=("adaptive", "adaptive", "mean")), "aggregation"),
    (dict(adaptive_normalization="mean"), "adaptive_normalization"),
    (dict(num_hypotheses=(64, 32)), "num_hypotheses"),
    (dict(num_hypotheses=(64, 32, 1)), "num_hypotheses"),
    (dict(interval_ratios=(4.0, 0.0, 1.0)), "interval_ratios"),
    (dict(feature_channels=(32, 16, 0)), "feature_channels"),
    (dict(unet_base_channels=0), "unet_base_channels"),
    (dict(distance_branch=False, fusion=True), "fusion"),
])
def test_impossible_values_raise_input_error(kwargs, field):
    with pytest.raises(InputError) as info:
        ModelConfig(**kwargs)
    assert info.value.field == field


def test_json_round_trip_and_errors():
    cfg = replace(ModelConfig.ramvsnet(), rfp=True, theta=0.3, num_hypotheses=(16, 8, 4))
    assert ModelConfig.from_json(cfg.to_json()) == cfg
    with pytest.raises(InputError):
        ModelConfig.from_json("{not json", source="w.safetensors")
    with pytest.raises(InputError) as info:
        ModelConfig.from_json('{"bogus": 1}', source="w.safetensors")
    assert info.value.source == "w.safetensors"
    with pytest.raises(InputError) as info:
        ModelConfig.from_json('{"theta": 7}', source="w.safetensors")
    assert info.value.field == "config.theta"


def test_aggregation_per_stage_and_its_normalization():
    from ramvsnet.models.cascade import CascadeMVSNet
    from ramvsnet.models.cost_volume import AdaptiveAggregation, VarianceAggregation

    assert ModelConfig.ramvsnet().stage_aggregations == ("adaptive",) * 3
    assert ModelConfig.ramvsnet().adaptive_normalization == "views"  # eq. (3)
    cfg = ModelConfig.ramvsnet(aggregation=["adaptive", "adaptive", "variance"], adaptive_normalization="weights")
    assert cfg.aggregation == ("adaptive", "adaptive", "variance")
    assert ModelConfig.from_json(cfg.to_json()) == cfg
    aggs = CascadeMVSNet(cfg).aggregations
    assert [type(a) for a in aggs] == [AdaptiveAggregation, AdaptiveAggregation, VarianceAggregation]
    assert aggs[0].normalization == aggs[1].normalization == "weights"


def test_per_stage_aggregation_through_set_overrides():
    from ramvsnet.training.config import TrainConfig, apply_overrides

    _, model = apply_overrides(TrainConfig(), ModelConfig.ramvsnet(),
                               ['model.aggregation=["variance","adaptive","adaptive"]',
                                "model.adaptive_normalization=weights"])
    assert model.stage_aggregations == ("variance", "adaptive", "adaptive")
    assert model.adaptive_normalization == "weights"
    with pytest.raises(InputError) as info:
        apply_overrides(TrainConfig(), ModelConfig.ramvsnet(), ['model.aggregation=["adaptive"]'])
    assert info.value.source == "--set" and info.value.field == "model.aggregation"
