"""``ramvsnet import cascade-stereo``: the imported model reproduces alibaba/cascade-stereo's own CasMVSNet outputs.

The fixture (tests/fixtures/cascade_stereo/, README.md there) holds a random-initialised reference CasMVSNet
checkpoint and what the reference code computed with it on 3 views of 128×160: per-stage depth, photometric
confidence and probabilities. Bound: the fp32 depth of every stage within 1e-3 of the depth range (measured:
about 2e-5; float32 round-off of two implementations, e.g. BatchNorm folded into the convolutions here).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from ramvsnet.cli import main
from ramvsnet.errors import InputError
from ramvsnet.geometry.hypotheses import refined_hypotheses
from ramvsnet.importers.cascade_stereo import (
    REFERENCE_COMMIT,
    cascade_stereo_config,
    import_cascade_stereo,
    key_mapping,
    reference_key,
)
from ramvsnet.io.cam_file import CamFile, write_cam_file
from ramvsnet.io.images import write_image
from ramvsnet.io.pair_file import write_pair_file
from ramvsnet.io.pfm import read_pfm
from ramvsnet.models.cascade import CascadeMVSNet
from ramvsnet.models.config import ModelConfig
from ramvsnet.models.weights import load_model, read_card, read_config

FIXTURE = Path(__file__).resolve().parents[1] / "fixtures" / "cascade_stereo"
CHECKPOINT = FIXTURE / "casmvsnet_random.ckpt"
#: Max |depth − reference depth| / (depth_max − depth_min), per stage.
DEPTH_BOUND = 1e-3


class NotATensor:
    """A custom class: a checkpoint holding an instance of it needs a full unpickle."""


@pytest.fixture(scope="module")
def reference() -> dict[str, np.ndarray]:
    with np.load(FIXTURE / "reference_outputs.npz") as data:
        return {k: data[k] for k in data.files}


@pytest.fixture(scope="module")
def imported(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return import_cascade_stereo(CHECKPOINT, tmp_path_factory.mktemp("imported") / "cas.safetensors")


def _inputs(ref: dict[str, np.ndarray]) -> tuple[torch.Tensor, ...]:
    images = torch.from_numpy(ref["images"]).permute(0, 3, 1, 2).float().div(255.0)[None]
    values = ref["depth_values"]
    return (images, torch.from_numpy(ref["intrinsics"])[None], torch.from_numpy(ref["extrinsics"])[None],
            torch.tensor([values[0]]), torch.tensor([values[-1]]))


def _depth_range(ref: dict[str, np.ndarray]) -> float:
    return float(ref["depth_values"][-1] - ref["depth_values"][0])


@pytest.mark.parametrize("path", ["inference", "training"])
def test_imported_model_reproduces_the_reference(imported: Path, reference: dict[str, np.ndarray],
                                                 path: str) -> None:
    """fp32, eval mode: the inference path (chunked cost volume) and the training path (autograd, grid_sample)."""
    model = load_model(imported)
    model.inference_precision = "fp32"
    assert not model.training
    context = torch.inference_mode() if path == "inference" else torch.enable_grad()
    with context:
        output = model(*_inputs(reference))
    span = _depth_range(reference)
    for s, stage in enumerate(output.stages, start=1):
        depth = stage.depth[0].detach().numpy()
        error = np.abs(depth - reference[f"depth_stage{s}"]).max() / span
        assert error < DEPTH_BOUND, f"stage {s}: depth off by {error:.2e} of the range"
        confidence = np.abs(stage.confidence[0].detach().numpy() - reference[f"confidence_stage{s}"])
        assert np.mean(confidence > 1e-3) < 1e-3, f"stage {s}: confidence max diff {confidence.max():.2e}"
        prob = stage.prob_volume[0].detach().numpy()
        assert np.abs(prob - reference[f"prob_stage{s}"].astype(np.float32)).max() < 2e-3  # stored as float16


def test_each_compatibility_field_matters(imported: Path, reference: dict[str, np.ndarray]) -> None:
    """Turning any reference-compatibility field back to this project's default breaks the agreement."""
    defaults = ModelConfig()
    inputs = _inputs(reference)
    span = _depth_range(reference)
    for name in ("image_normalization", "warp_convention", "depth_upsampling", "hypothesis_window",
                 "base_interval_divisor"):
        model = load_model(imported)
        model.inference_precision = "fp32"
        model.config = replace(model.config, **{name: getattr(defaults, name)})
        with torch.inference_mode():
            depth = model(*inputs).final.depth[0].numpy()
        assert np.abs(depth - reference["depth_stage3"]).max() / span > 10 * DEPTH_BOUND, name


def test_module_prefix_is_accepted(tmp_path: Path, imported: Path) -> None:
    checkpoint = torch.load(CHECKPOINT, map_location="cpu", weights_only=True)
    prefixed = {"model": {f"module.{k}": v for k, v in checkpoint["model"].items()}, "epoch": 15}
    torch.save(prefixed, tmp_path / "dp.ckpt")
    out = import_cascade_stereo(tmp_path / "dp.ckpt", tmp_path / "dp.safetensors")
    a, b = load_model(out).state_dict(), load_model(imported).state_dict()
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    assert read_card(out)["source"]["epoch"] == 15


def test_a_different_state_dict_is_refused_with_its_keys(tmp_path: Path) -> None:
    state = dict(torch.load(CHECKPOINT, map_location="cpu", weights_only=True)["model"])
    del state["cost_regularization.1.conv7.bn.running_var"]
    state["refine_network.conv1.conv.weight"] = torch.zeros(32, 4, 3, 3)
    torch.save({"model": state}, tmp_path / "other.ckpt")
    with pytest.raises(InputError) as caught:
        import_cascade_stereo(tmp_path / "other.ckpt", tmp_path / "other.safetensors")
    message = str(caught.value)
    assert "other.ckpt" in message and "\n" not in message
    assert "missing 1 [cost_regularization.1.conv7.bn.running_var]" in message
    assert "unexpected 1 [refine_network.conv1.conv.weight]" in message
    assert not (tmp_path / "other.safetensors").exists()


def test_long_key_lists_are_truncated(tmp_path: Path) -> None:
    torch.save({"model": {f"layer{i}.weight": torch.zeros(1) for i in range(40)}}, tmp_path / "foreign.ckpt")
    with pytest.raises(InputError) as caught:
        import_cascade_stereo(tmp_path / "foreign.ckpt", tmp_path / "w.safetensors")
    message = str(caught.value)
    assert "missing 238 [" in message and "(232 more)" in message and "unexpected 40 [" in message
    assert len(message) < 1000


def test_a_wrong_shape_is_refused(tmp_path: Path) -> None:
    state = dict(torch.load(CHECKPOINT, map_location="cpu", weights_only=True)["model"])
    state["feature.out2.weight"] = torch.zeros(8, 32, 3, 3)
    torch.save({"model": state}, tmp_path / "shape.ckpt")
    with pytest.raises(InputError, match=r"model\.feature\.out2\.weight: has shape \(8, 32, 3, 3\)"):
        import_cascade_stereo(tmp_path / "shape.ckpt", tmp_path / "w.safetensors")


def test_a_checkpoint_that_needs_a_full_unpickle_is_refused(tmp_path: Path) -> None:
    state = torch.load(CHECKPOINT, map_location="cpu", weights_only=True)["model"]
    torch.save({"model": state, "args": NotATensor()}, tmp_path / "pickled.ckpt")
    with pytest.raises(InputError) as caught:
        import_cascade_stereo(tmp_path / "pickled.ckpt", tmp_path / "w.safetensors")
    message = str(caught.value)
    assert message.startswith(str(tmp_path / "pickled.ckpt")) and "full unpickle" in message
    assert "NotATensor" in message and "\n" not in message


@pytest.mark.parametrize("content", [b"not a checkpoint", b""])
def test_unreadable_files_are_refused(tmp_path: Path, content: bytes) -> None:
    (tmp_path / "bad.ckpt").write_bytes(content)
    with pytest.raises(InputError, match="is not a readable PyTorch checkpoint"):
        import_cascade_stereo(tmp_path / "bad.ckpt", tmp_path / "w.safetensors")
    with pytest.raises(InputError, match="does not exist"):
        import_cascade_stereo(tmp_path / "absent.ckpt", tmp_path / "w.safetensors")


def test_the_card_records_source_mapping_and_config(imported: Path) -> None:
    card = json.loads(imported.with_suffix(".json").read_text(encoding="utf-8"))
    assert card == read_card(imported)
    assert card["source"]["sha256"] == hashlib.sha256(CHECKPOINT.read_bytes()).hexdigest()
    assert card["importer"]["checked_against_commit"] == REFERENCE_COMMIT
    mapping = card["key_mapping"]
    assert len(mapping) == 238 and mapping == key_mapping()
    assert mapping["feature.inner1.bias"] == "features.top_down.lateral_half.bias"
    assert mapping["cost_regularization.2.conv11.bn.running_mean"] == "regularizations.2.up0.1.running_mean"
    assert mapping["cost_regularization.0.prob.weight"] == "prob_heads.0.conv.weight"
    assert ModelConfig(**card["config"]) == read_config(imported) == cascade_stereo_config()


def test_mapping_covers_every_casmvsnet_tensor_once() -> None:
    ours = CascadeMVSNet(cascade_stereo_config()).state_dict()
    references = [reference_key(k) for k in ours]
    assert len(set(references)) == len(ours)
    with pytest.raises(ValueError):
        reference_key("distance_heads.0.conv.weight")


def test_out_must_be_safetensors(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"\.safetensors"):
        import_cascade_stereo(CHECKPOINT, tmp_path / "w.json")


def test_cascade_stereo_window() -> None:
    """D planes from c − D/2·Δ to c + D/2·Δ inclusive, not confined to the range; half-pixel upsampling."""
    prev = torch.tensor([[[500.0, 600.0], [700.0, 800.0]]])
    interval = torch.tensor([3.0])
    planes = refined_hypotheses(prev, 8, interval, torch.tensor([550.0]), torch.tensor([750.0]), 4, 4,
                                window="cascade-stereo", upsampling="half-pixel")
    centre = torch.nn.functional.interpolate(prev[:, None], size=(4, 4), mode="bilinear", align_corners=False)[:, 0]
    torch.testing.assert_close(planes[:, 0], centre - 12.0)
    torch.testing.assert_close(planes[:, -1], centre + 12.0)
    torch.testing.assert_close(planes[:, 1] - planes[:, 0], torch.full_like(centre, 24.0 / 7), atol=1e-4, rtol=0)
    assert float(planes.min()) < 550.0 and float(planes.max()) > 750.0


@pytest.mark.parametrize("field, value", [("image_normalization", "bgr"), ("warp_convention", "torch"),
                                          ("depth_upsampling", "nearest"), ("hypothesis_window", "free"),
                                          ("base_interval_divisor", 0), ("base_interval_divisor", "192")])
def test_compatibility_fields_are_validated(field: str, value: object) -> None:
    with pytest.raises(InputError, match=field):
        ModelConfig(**{field: value})
    config = cascade_stereo_config()
    assert ModelConfig.from_json(config.to_json()) == config
    assert ModelConfig().warp_convention == "aligned" and ModelConfig().base_interval_divisor is None


def test_infer_command_runs_the_imported_weights(tmp_path: Path, imported: Path,
                                                 reference: dict[str, np.ndarray]) -> None:
    """`ramvsnet infer --model casmvsnet --weights W --precision fp32` on the fixture's views gives its depth."""
    scene = tmp_path / "scene"
    values = reference["depth_values"]
    interval = float(values[1] - values[0])
    for v in range(3):
        write_image(scene / "images" / f"{v:08d}.png", reference["images"][v])
        write_cam_file(scene / "cams" / f"{v:08d}_cam.txt",
                       CamFile(reference["extrinsics"][v], reference["intrinsics"][v], float(values[0]), interval,
                               len(values), float(values[-1])))
    write_pair_file(scene / "pair.txt", {0: [(1, 2.0), (2, 1.0)], 1: [(0, 2.0), (2, 1.0)], 2: [(0, 1.0), (1, 1.0)]})
    run = tmp_path / "run"
    status = main(["infer", str(scene), "--out", str(run), "--model", "casmvsnet", "--weights", str(imported),
                   "--views", "3", "--only", "0", "--precision", "fp32", "--quiet"])
    assert status == 0
    depth = read_pfm(run / "depth" / "00000000.pfm")
    depth = depth[0] if isinstance(depth, tuple) else depth
    error = np.abs(np.asarray(depth) - reference["depth_stage3"]).max() / _depth_range(reference)
    assert error < DEPTH_BOUND
    assert json.loads((run / "run.json").read_text())["model"] == "casmvsnet"
