from __future__ import annotations

import pytest

from ramvsnet.training.config import TrainConfig
from ramvsnet.training.presets import get_preset
from ramvsnet.training.schedule import distance_enabled, epoch_of_step, learning_rate


def test_warmup_then_milestones_match_hand_computed_rates():
    config = TrainConfig(lr=1e-3, warmup_steps=4, warmup_start_factor=0.25, lr_milestones=(2, 3), lr_gamma=0.5)
    per_epoch = 5
    expected = {0: 0.25e-3, 1: 0.4375e-3, 2: 0.625e-3, 3: 0.8125e-3, 4: 1e-3,  # warm-up, epoch 0
                5: 1e-3, 9: 1e-3,                                            # epoch 1
                10: 0.5e-3, 14: 0.5e-3,                                      # epoch 2: first halving
                15: 0.25e-3, 30: 0.25e-3}                                    # epoch 3 and later
    for step, lr in expected.items():
        assert learning_rate(config, step, per_epoch) == pytest.approx(lr, rel=1e-12), step


def test_dtu_preset_is_the_paper_schedule():
    config = get_preset("dtu").train
    per_epoch = 1000  # longer than the 500 warm-up steps
    after_warmup = [learning_rate(config, e * per_epoch + 999, per_epoch) for e in range(16)]
    assert after_warmup[:10] == [pytest.approx(1e-3)] * 10
    assert after_warmup[10:12] == [pytest.approx(5e-4)] * 2
    assert after_warmup[12:14] == [pytest.approx(2.5e-4)] * 2
    assert after_warmup[14:] == [pytest.approx(1.25e-4)] * 2
    assert [distance_enabled(config, e) for e in range(16)] == [False] * 10 + [True] * 6
    assert (config.num_views, config.crop_height, config.crop_width, config.batch_size) == (5, 512, 640, 2)


def test_distance_term_switches_on_at_its_epoch():
    config = TrainConfig(distance_start_epoch=3)
    assert [distance_enabled(config, epoch_of_step(s, 4)) for s in (0, 11, 12, 40)] == [False, False, True, True]
