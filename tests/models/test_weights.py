"""Weight files: round trip, stored config and card, corrupt and foreign files."""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch
from safetensors.torch import save_file

from ramvsnet.errors import InputError
from ramvsnet.models.cascade import CascadeMVSNet
from ramvsnet.models.config import ModelConfig
from ramvsnet.models.weights import load_model, read_card, read_config, save_weights
from tests.models.helpers import plane_batch, tiny_config


@pytest.mark.parametrize("base", [ModelConfig.ramvsnet(), replace(ModelConfig.casmvsnet(), rfp=True)])
def test_round_trip_gives_identical_outputs(tmp_path, base):
    torch.manual_seed(0)
    model = CascadeMVSNet(tiny_config(base, theta=0.2))
    batch = plane_batch(views=2, height=32, width=32)
    model.forward_batch(batch)  # one training pass so BN running statistics differ from their init
    model.eval()
    path = save_weights(model, tmp_path / "sub" / "w.safetensors", {"dataset": "plane", "epochs": 1})
    loaded = load_model(path)
    assert loaded.config == model.config and not loaded.training
    assert read_config(path) == model.config and read_card(path) == {"dataset": "plane", "epochs": 1}
    with torch.inference_mode():
        a, b = model.forward_batch(batch), loaded.forward_batch(batch)
    for sa, sb in zip(a.stages, b.stages):
        assert torch.equal(sa.depth, sb.depth) and torch.equal(sa.prob_volume, sb.prob_volume)


def test_corrupt_missing_and_foreign_files_raise_input_error(tmp_path):
    model = CascadeMVSNet(tiny_config())
    path = save_weights(model, tmp_path / "w.safetensors", {})
    data = path.read_bytes()
    corrupt = tmp_path / "corrupt.safetensors"
    corrupt.write_bytes(data[: len(data) // 2])
    garbage = tmp_path / "garbage.safetensors"
    garbage.write_bytes(b"\x00\x01not a weights file at all")
    foreign = tmp_path / "foreign.safetensors"
    save_file({"x": torch.zeros(2)}, str(foreign))
    for bad in (corrupt, garbage, foreign, tmp_path / "missing.safetensors"):
        with pytest.raises(InputError) as info:
            load_model(bad)
        assert str(bad) in str(info.value)


def test_tensors_not_matching_the_config_raise_input_error(tmp_path):
    model = CascadeMVSNet(tiny_config())
    path = save_weights(model, tmp_path / "w.safetensors", {})
    # Same tensors, but a config claiming no distance branch: unexpected tensors.
    from safetensors import safe_open
    with safe_open(str(path), framework="pt") as f:
        meta = f.metadata()
        tensors = {k: f.get_tensor(k) for k in f.keys()}
    meta["config"] = tiny_config(ModelConfig.casmvsnet()).to_json()
    save_file(tensors, str(tmp_path / "mismatch.safetensors"), metadata=meta)
    with pytest.raises(InputError) as info:
        load_model(tmp_path / "mismatch.safetensors")
    assert info.value.field == "tensors"


@pytest.mark.parametrize("value", [float("nan"), float("inf"), float("-inf")])
def test_non_finite_tensors_are_refused_naming_the_tensor(tmp_path, value):
    model = CascadeMVSNet(tiny_config())
    with torch.no_grad():
        name, tensor = next((n, p) for n, p in model.named_parameters() if p.dim() > 1)
        tensor.view(-1)[3] = value
    path = save_weights(model, tmp_path / "w.safetensors", {})
    with pytest.raises(InputError) as info:
        load_model(path)
    assert info.value.source == str(path) and info.value.field == name and "NaN or infinite" in str(info.value)


def test_infer_with_nan_weights_is_one_line_and_writes_nothing(tmp_path, plane_scene, capsys):
    from ramvsnet.cli import main

    model = CascadeMVSNet(tiny_config())
    with torch.no_grad():
        next(model.parameters()).fill_(float("nan"))
    path = save_weights(model, tmp_path / "nan.safetensors", {})
    out = tmp_path / "run"
    assert main(["infer", str(plane_scene), "--out", str(out), "--weights", str(path), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "nan.safetensors" in err and "NaN or infinite" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([plane_scene.name, path.name])  # no run, no temp
