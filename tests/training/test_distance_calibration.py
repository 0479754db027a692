"""Distance calibration: the crossing error it measures, the sign of the offsets, and the heads it shifts."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from ramvsnet.inference.run_folder import StageVolumes
from ramvsnet.models.cascade import CascadeMVSNet
from ramvsnet.models.config import ModelConfig
from ramvsnet.models.weights import load_model, read_card, save_weights
from ramvsnet.training import distance_calibration, theta_selection
from ramvsnet.training.distance_calibration import (
    StageCalibration,
    StageCrossing,
    apply_calibration,
    crossing_errors,
    fit,
    summarise,
    write_calibration,
)
from tests.models.helpers import plane_batch

TAU = 10.0


def _stage(gt: np.ndarray, spacing: float, planes: int, shift: float) -> StageVolumes:
    """Planes centred on GT, S crossing ``shift`` spacings behind GT, P peaked at GT."""
    k = (np.arange(planes) - (planes - 1) / 2)[:, None, None]
    hypotheses = gt[None] + k * spacing
    sdf = np.tanh((gt[None] + shift * spacing - hypotheses) / (TAU * spacing))
    prob = np.exp(-((hypotheses - gt[None]) / spacing) ** 2)
    return StageVolumes(prob=(prob / prob.sum(0)).astype(np.float32), sdf=sdf.astype(np.float32),
                        hypotheses=hypotheses.astype(np.float32))


def _run_and_scene(stages_of_view: dict[int, list[StageVolumes]], gts: dict[int, np.ndarray]):
    run = SimpleNamespace(info=lambda: SimpleNamespace(view_ids=list(stages_of_view)),
                          read_volumes=lambda view: stages_of_view[view], volumes_path=lambda view: Path(f"{view}"))
    scene = SimpleNamespace(views={v: SimpleNamespace(load_depth=lambda g=g: g) for v, g in gts.items()})
    return run, scene


def test_crossing_errors_recover_a_known_offset_per_stage() -> None:
    """S crossing 0.3 spacings behind GT at stage 1 (quarter size) and 0.2 in front at stage 2: the errors are
    those, in each stage's own spacing; pixels without GT and pixels whose stage depth is off by more than one
    spacing do not enter."""
    gt = np.full((8, 12), 500.0)
    gt[0, 0] = 0.0  # no GT
    quarter = gt[::2, ::2]
    stages = [_stage(quarter, 4.0, 16, 0.3), _stage(gt, 1.0, 8, -0.2)]
    right = stages[1]
    prob = np.zeros_like(right.prob)
    prob[-1] = 1.0  # the stage depth on the last plane, 3.5 spacings behind GT
    wrong = StageVolumes(prob=prob, sdf=right.sdf, hypotheses=right.hypotheses)
    run, scene = _run_and_scene({0: stages, 1: [stages[0], wrong]}, {0: gt, 1: gt})
    errors = crossing_errors(run, scene, TAU)
    for stage, expected in ((0, 0.3), (1, -0.2)):  # S has the target's slope, so both errors are the shift
        np.testing.assert_allclose(errors[stage].distance, expected, atol=1e-3)
        np.testing.assert_allclose(errors[stage].crossing, expected, atol=1e-3)
        np.testing.assert_allclose(errors[stage].slope, -1.0, atol=1e-3)
    assert errors[0].distance.size == 2 * (quarter.size - 1)
    assert errors[1].distance.size == gt.size - 1  # view 1's stage 2 is off


def test_calibration_puts_a_flat_offset_distance_back_on_target() -> None:
    """S at half the target's slope with its crossing 0.25 spacings in front of GT: the fit gives gain 2 and offset
    +0.125 (the distance at GT is −0.125), and S' = tanh(α (atanh S + β/τ)) then has slope −1, distance 0 and its
    crossing on GT."""
    gt = np.full((4, 4), 300.0)
    stage = _stage(gt, 2.0, 8, -0.25)
    flat = StageVolumes(prob=stage.prob, sdf=np.tanh(0.5 * np.arctanh(stage.sdf)), hypotheses=stage.hypotheses)
    run, scene = _run_and_scene({0: [flat]}, {0: gt})
    before = summarise(crossing_errors(run, scene, TAU)[0])
    assert before.distance_median == pytest.approx(-0.125, abs=1e-3)
    assert before.slope_median == pytest.approx(-0.5, abs=1e-3)
    assert before.crossing_median == pytest.approx(-0.25, abs=1e-3) and before.pixels == gt.size
    (calibration,) = fit([before], gain=True)
    assert calibration.gain == pytest.approx(2.0, abs=1e-2)
    assert calibration.offset_planes == pytest.approx(0.125, abs=1e-3)
    sdf = np.tanh(calibration.gain * (np.arctanh(flat.sdf) + calibration.offset_planes / TAU))
    run, scene = _run_and_scene({0: [StageVolumes(prob=flat.prob, sdf=sdf, hypotheses=flat.hypotheses)]}, {0: gt})
    after = summarise(crossing_errors(run, scene, TAU)[0])
    assert after.distance_median == pytest.approx(0.0, abs=1e-4)
    assert after.slope_median == pytest.approx(-1.0, abs=1e-3)
    assert after.crossing_median == pytest.approx(0.0, abs=1e-3)


def test_the_default_fit_only_shifts() -> None:
    """Without ``gain`` every gain is 1 (a flat or even rising S is not refused: only the offset is fitted)."""
    stages = [StageCrossing(-0.15, -0.74, -0.2, 0.3, 9), StageCrossing(0.05, 0.2, 0.0, 0.1, 9)]
    assert fit(stages) == (StageCalibration(1.0, 0.15), StageCalibration(1.0, -0.05))


def test_fit_refuses_a_distance_that_does_not_fall_through_the_surface() -> None:
    with pytest.raises(ValueError, match="stage 2"):
        fit([StageCrossing(0.0, -1.0, 0.0, 0.1, 9), StageCrossing(0.0, 0.2, 0.0, 0.1, 9)], gain=True)


def test_apply_calibration_changes_only_the_distance_outputs() -> None:
    torch.manual_seed(0)
    config = ModelConfig.ramvsnet(num_hypotheses=(8, 4, 4))
    model = CascadeMVSNet(config).eval()
    calibrated = CascadeMVSNet(config).eval()
    calibrated.load_state_dict(model.state_dict())
    calibration = (StageCalibration(1.5, 0.5), StageCalibration(1.0, -0.2), StageCalibration(0.8, 0.3))
    apply_calibration(calibrated, calibration)
    batch = plane_batch(views=3, height=64, width=64)
    with torch.no_grad():
        a, b = model.forward_batch(batch), calibrated.forward_batch(batch)
    for s, stage in enumerate(calibration):
        sa, sb = a.stages[s].distance_volume, b.stages[s].distance_volume
        expected = torch.tanh(stage.gain * (torch.atanh(sa.clamp(-0.999, 0.999))
                                            + stage.offset_planes / config.sdf_scale_planes))
        torch.testing.assert_close(sb, expected, atol=2e-4, rtol=0)
        torch.testing.assert_close(a.stages[s].prob_volume, b.stages[s].prob_volume)


def test_write_calibration_keeps_the_card_and_records_the_offsets(tmp_path: Path) -> None:
    torch.manual_seed(0)
    weights = save_weights(CascadeMVSNet(ModelConfig.ramvsnet(num_hypotheses=(8, 4, 4))), tmp_path / "in.safetensors",
                           card={"note": "untrained"})
    before = [StageCrossing(-1.0, -0.5, -2.0, 2.0, 5), StageCrossing(0.1, -1.0, 0.2, 0.2, 5),
              StageCrossing(-0.2, -0.8, -0.3, 0.3, 5)]
    out = write_calibration(weights, tmp_path / "out.safetensors", fit(before, gain=True), before, None)
    card = read_card(out)
    assert card["note"] == "untrained"
    stages = card["distance_calibration"]["stages"]
    assert [s["offset_planes"] for s in stages] == [1.0, -0.1, 0.2]
    assert [s["gain"] for s in stages] == [2.0, 1.0, 1.25]
    assert json.loads((tmp_path / "out.json").read_text()) == card
    old, new = load_model(weights).distance_heads[2].conv, load_model(out).distance_heads[2].conv
    torch.testing.assert_close(new.bias, (old.bias + 0.2 / TAU) * 1.25)
    torch.testing.assert_close(new.weight, old.weight * 1.25)


def test_main_refuses_a_model_without_distance_branch(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setattr(theta_selection, "SCENES", 1)
    monkeypatch.setattr(theta_selection, "VIEWS", 3)
    monkeypatch.setattr(theta_selection, "SIZES", ((64, 64),))
    baseline = save_weights(CascadeMVSNet(ModelConfig.casmvsnet(num_hypotheses=(8, 4, 4))), tmp_path / "c.safetensors")
    assert distance_calibration.main([str(baseline)]) == 2
    err = capsys.readouterr().err
    assert "no distance branch" in err and len(err.strip().splitlines()) == 1
