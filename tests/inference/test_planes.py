"""Plane counts at inference: ``--planes`` parsing and the default that keeps the trained relative spacing."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ramvsnet.cli import main
from ramvsnet.errors import InputError
from ramvsnet.inference.planes import (
    MAX_PLANES,
    default_planes,
    epipolar_length_px,
    longest_side_for_planes,
    parse_planes,
    stage1_planes_needed,
)


@pytest.mark.parametrize("text", ["64,32", "64,32,8,4", "64,32,1", "64,300,8", "a,b,c", "-4,2,2", "64, 32, 8.5", ""])
def test_bad_planes_are_refused(text):
    with pytest.raises(InputError, match="--planes"):
        parse_planes(text)


def test_good_planes_parse():
    assert parse_planes("64,32,8") == (64, 32, 8)
    assert parse_planes(" 2, 256 ,2") == (2, 256, 2)


def test_default_keeps_the_trained_epipolar_step():
    card = {"trained_relative_spacing": {"epipolar_px_median": 0.5}}  # trained: half a pixel per stage-1 plane
    assert default_planes((64, 32, 8), card, [20.0, 25.0, 30.0]) == (64, 32, 8)  # 25 px / 0.5 + 1 < 64
    wide = default_planes((64, 32, 8), card, [100.0, 100.0])  # 4× the image size or baseline: more planes
    assert wide == (201, 32, 8) and 100.0 / (wide[0] - 1) <= 0.5
    assert default_planes((64, 32, 8), card, [1000.0])[0] == 256  # capped
    assert default_planes((64, 32, 8), {}, [1000.0]) == (64, 32, 8)  # old cards: as trained
    assert default_planes((64, 32, 8), card, []) == (64, 32, 8)


def test_epipolar_length_of_a_stereo_pair_is_its_disparity_range():
    """Rectified pair, f = 100 px, baseline 10: disparity f·B/z, so the sweep from z = 50 to 100 moves 10 px."""
    k = np.array([[100.0, 0, 32], [0, 100.0, 24], [0, 0, 1]])
    ref, src = np.eye(4), np.eye(4)
    src[0, 3] = -10.0
    assert abs(epipolar_length_px(k, ref, k, src, 50.0, 100.0) - (100 * 10 / 50 - 100 * 10 / 100)) < 1e-9


def test_infer_planes_option(plane_scene, tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["infer", str(plane_scene), "--out", str(out), "--model", "casmvsnet", "--views", "2",
                 "--planes", "16,8,4", "--quiet"]) == 0
    info = json.loads((out / "run.json").read_text())
    assert info["model_config"]["num_hypotheses"] == [16, 8, 4]
    capsys.readouterr()
    assert main(["infer", str(plane_scene), "--out", str(tmp_path / "bad"), "--planes", "16,8", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--planes" in err[0]
    assert not (tmp_path / "bad").exists()


def test_infer_fusion_fallback_drop_and_guard_are_recorded(plane_scene, tmp_path):
    out = tmp_path / "run"
    assert main(["infer", str(plane_scene), "--out", str(out), "--views", "2", "--fusion-fallback", "drop",
                 "--min-kept-mass", "0.01", "--theta", "0.1", "--quiet"]) == 0
    info = json.loads((out / "run.json").read_text())
    assert info["model_config"]["fusion_fallback"] == "drop"
    assert info["model_config"]["fusion_min_kept_mass"] == 0.01
    assert (out / "kept_mass" / "00000000.pfm").is_file()
    assert main(["infer", str(plane_scene), "--out", str(tmp_path / "b"), "--min-kept-mass", "1.5", "--quiet"]) == 2


def test_needed_planes_and_the_size_that_fits_them():
    card = {"trained_relative_spacing": {"epipolar_px_median": 0.75}}
    assert stage1_planes_needed(card, [300.0, 290.0, 310.0]) == 401  # 300 px / 0.75 + 1, before the cap
    assert stage1_planes_needed({}, [300.0]) is None and stage1_planes_needed(card, [0.0]) is None
    longest = longest_side_for_planes(1600, 401)
    assert longest == 1020
    # L scales with the image size: at the suggested side the rule fits the cap, one pixel more it would not
    assert stage1_planes_needed(card, [300.0 * longest / 1600]) <= MAX_PLANES
    assert stage1_planes_needed(card, [300.0 * (longest + 2) / 1600]) > MAX_PLANES
    assert longest_side_for_planes(640, 150) == 640


def test_a_capped_default_warns_once_with_the_size_that_fits(caplog):
    from types import SimpleNamespace

    from ramvsnet.inference.runner import _warn_capped_planes

    scene = SimpleNamespace(root="SCENE")
    with caplog.at_level("WARNING", logger="ramvsnet.inference.runner"):
        _warn_capped_planes(scene, (1200, 1600), 150)
        _warn_capped_planes(scene, (1200, 1600), None)
        assert not caplog.records
        _warn_capped_planes(scene, (1200, 1600), 401)
    assert len(caplog.records) == 1
    message = caplog.records[0].getMessage()
    assert "SCENE" in message and "401 planes" in message and "--max-size 1020" in message
