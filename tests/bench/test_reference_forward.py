"""bench.reference_forward: no checkout, no keys; the reference's inputs are ours in its layout; its import leaves
no top-level ``models`` or ``utils`` behind."""

from __future__ import annotations

import os
import sys

import pytest
import torch

from bench import reference_forward as rf
from bench.forward import make_inputs

FAKE_REFERENCE = '''
import torch
from utils import local_pcd  # as the real module.py does


class CascadeMVSNet(torch.nn.Module):
    def __init__(self, **kwargs):
        super().__init__()
        self.kwargs = kwargs
        self.helper = local_pcd
'''


def test_without_a_checkout_every_key_is_left_out(monkeypatch, capsys, tmp_path):
    monkeypatch.delenv(rf.REFERENCE_ENV, raising=False)
    assert rf.run() == dict.fromkeys(rf.KEYS)
    assert rf.REFERENCE_ENV in capsys.readouterr().err
    monkeypatch.setenv(rf.REFERENCE_ENV, str(tmp_path))
    assert rf.run() == dict.fromkeys(rf.KEYS)
    assert str(tmp_path / "CasMVSNet" / "models" / "cas_mvsnet.py") in capsys.readouterr().err


def test_the_reference_is_built_without_leaving_its_modules(tmp_path, monkeypatch):
    models = tmp_path / "CasMVSNet" / "models"
    models.mkdir(parents=True)
    (models / "__init__.py").write_text("")
    (models / "cas_mvsnet.py").write_text(FAKE_REFERENCE)
    monkeypatch.setitem(sys.modules, "utils", "a module of the caller's")
    path_before = list(sys.path)
    reference = rf.build_reference(tmp_path / "CasMVSNet")
    assert reference.kwargs["ndepths"] == [48, 32, 8] and reference.kwargs["depth_interals_ratio"] == [4, 2, 1]
    assert not reference.training
    assert sys.modules["utils"] == "a module of the caller's"
    assert "models" not in sys.modules and "models.cas_mvsnet" not in sys.modules
    assert sys.path == path_before


def test_reference_inputs_are_the_same_cameras_per_stage() -> None:
    images, proj, depth_values = rf.reference_inputs()
    our_images, intrinsics, extrinsics, depth_min, depth_max = make_inputs()
    assert torch.equal(images, our_images)
    point = torch.tensor([30.0, -20.0, 700.0, 1.0])
    for stage, scale in ((1, 0.25), (2, 0.5), (3, 1.0)):
        mats = proj[f"stage{stage}"]
        assert mats.shape == (1, rf.VIEWS, 2, 4, 4)
        for view in range(rf.VIEWS):
            theirs = mats[0, view, 1] @ mats[0, view, 0] @ point
            ours = intrinsics[0, view] @ (extrinsics[0, view] @ point)[:3]
            assert theirs[:2] / theirs[2] == pytest.approx((ours[:2] / ours[2] * scale).tolist(), rel=1e-5)
    assert depth_values.shape == (1, rf.REFERENCE_DEPTH_SAMPLES)
    assert depth_values[0, 0] == depth_min[0] and depth_values[0, -1] == pytest.approx(float(depth_max[0]))


@pytest.mark.skipif(rf.REFERENCE_ENV not in os.environ,
                    reason="needs a checkout of alibaba/cascade-stereo in CASCADE_STEREO_DIR")
def test_the_real_reference_runs_on_the_bench_inputs() -> None:
    root = rf.reference_root()
    assert root is not None
    reference = rf.build_reference(root)
    images, proj, depth_values = rf.reference_inputs()
    with torch.inference_mode():  # a 128×160 crop of the views: the cameras stay valid for it
        depth = reference(images[..., :128, :160], proj, depth_values)["depth"]
    assert depth.shape == (1, 128, 160)
