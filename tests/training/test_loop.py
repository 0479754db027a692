from __future__ import annotations

import json

import torch

from ramvsnet.models.weights import load_model, read_card
from ramvsnet.training.loop import TrainRequest, train
from ramvsnet.training.presets import build_model_config, get_preset


def _request(scene, out, **kwargs) -> TrainRequest:
    preset = get_preset("tiny")
    return TrainRequest(config=preset.train, model_config=build_model_config("ramvsnet", preset), data=[scene],
                        out=out, progress=False, preset="tiny", **kwargs)


def _losses(records):
    return [(r.step, r.loss, tuple(r.depth), r.distance and tuple(r.distance)) for r in records]


def test_same_seed_same_losses_and_resume_continues_exactly(tiny_scene, tmp_path):
    # tiny preset: 3 items → 3 steps per epoch, 2 epochs; the distance term turns on at epoch 1 (step 3).
    full = train(_request(tiny_scene, tmp_path / "full"))
    assert full.finished and full.step == 6 and full.weights is not None
    assert full.records[2].distance is None and full.records[3].distance is not None

    stopped = train(_request(tiny_scene, tmp_path / "split", max_steps=4))
    assert not stopped.finished and stopped.weights is None
    assert _losses(stopped.records) == _losses(full.records[:4])  # same seed → identical numbers

    resumed = train(_request(tiny_scene, tmp_path / "split", resume=True))
    assert resumed.finished and [r.step for r in resumed.records] == [4, 5]
    assert _losses(resumed.records) == _losses(full.records[4:])
    for name, value in full.model.state_dict().items():
        assert torch.equal(value, resumed.model.state_dict()[name]), name

    log = [json.loads(line) for line in (tmp_path / "split" / "log.jsonl").read_text().splitlines()]
    assert [r["step"] for r in log] == list(range(6))
    card = read_card(full.weights)
    assert card["steps"] == 6 and card["seed"] == 0 and "loss_last10pct" in card["metrics"]
    assert json.loads((tmp_path / "full" / "card.json").read_text()) == card
    model = load_model(full.weights)
    assert model.config == full.model.config


def test_trainable_trains_only_what_it_names(tiny_scene, tmp_path):
    import dataclasses

    import pytest

    from ramvsnet.errors import InputError

    preset = get_preset("tiny")
    start = train(_request(tiny_scene, tmp_path / "start", max_steps=1, export_on_stop=True))
    config = dataclasses.replace(preset.train, trainable=("distance_heads",), distance_start_epoch=0)
    request = TrainRequest(config=config, model_config=build_model_config("ramvsnet", preset), data=[tiny_scene],
                           out=tmp_path / "heads", progress=False, preset="tiny", max_steps=2,
                           init_weights=start.weights, export_on_stop=True)
    result = train(request)
    before, after = start.model.state_dict(), result.model.state_dict()
    changed = {name for name in before if not torch.equal(before[name], after[name])}
    assert changed and all(name.startswith("distance_heads.") for name in changed)
    assert any(name.startswith("distance_heads.") and name.endswith("weight") for name in changed)
    # batch norms of the frozen trunk kept their running statistics (the loop ran them in eval mode)
    assert not any("running_" in name or "num_batches" in name for name in changed)
    assert read_card(result.weights)["train_config"]["trainable"] == ["distance_heads"]
    wrong = dataclasses.replace(config, trainable=("distance_head",))
    with pytest.raises(InputError, match="trainable.*'distance_head' names no parameter"):
        train(dataclasses.replace(request, config=wrong, out=tmp_path / "wrong"))
    with pytest.raises(InputError, match="trainable"):
        dataclasses.replace(config, trainable=("",))


def test_min_views_trains_on_drawn_view_counts(tiny_scene, tmp_path, monkeypatch):
    """``min_views``: the loop hands the model batches of the drawn N (here 2 or 3 of a 3-view scene), and the card
    records the setting."""
    import dataclasses

    from ramvsnet.models.cascade import CascadeMVSNet

    seen: list[int] = []
    forward = CascadeMVSNet.forward

    def recording(self, images, *args, **kwargs):
        seen.append(images.shape[1])
        return forward(self, images, *args, **kwargs)

    monkeypatch.setattr(CascadeMVSNet, "forward", recording)
    preset = get_preset("tiny")
    config = dataclasses.replace(preset.train, num_views=3, min_views=2, epochs=3)
    result = train(TrainRequest(config=config, model_config=build_model_config("ramvsnet", preset),
                                data=[tiny_scene], out=tmp_path / "mixed", progress=False, preset="tiny"))
    assert result.finished and set(seen) == {2, 3}
    assert read_card(result.weights)["train_config"]["min_views"] == 2
