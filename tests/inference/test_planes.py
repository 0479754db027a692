"""Plane counts at inference: ``--planes`` parsing and the default that keeps the trained relative spacing."""

from __future__ import annotations

import json

import pytest

from ramvsnet.cli import main
from ramvsnet.errors import InputError
from ramvsnet.inference.planes import default_planes, parse_planes, relative_range


@pytest.mark.parametrize("text", ["64,32", "64,32,8,4", "64,32,1", "64,300,8", "a,b,c", "-4,2,2", "64, 32, 8.5", ""])
def test_bad_planes_are_refused(text):
    with pytest.raises(InputError, match="--planes"):
        parse_planes(text)


def test_good_planes_parse():
    assert parse_planes("64,32,8") == (64, 32, 8)
    assert parse_planes(" 2, 256 ,2") == (2, 256, 2)


def test_default_keeps_the_trained_relative_spacing():
    rho = relative_range(500.0, 900.0) / 63  # trained: 64 planes over 500-900
    card = {"trained_relative_spacing": {"median": rho}}
    assert default_planes((64, 32, 8), card, [(500.0, 900.0)] * 3) == (64, 32, 8)
    wide = default_planes((64, 32, 8), card, [(200.0, 1800.0)])  # a much wider relative range needs more planes
    assert wide[0] > 64 and wide[1:] == (32, 8)
    spacing = relative_range(200.0, 1800.0) / (wide[0] - 1)
    assert spacing <= rho * (1 + 1e-9)
    assert default_planes((64, 32, 8), card, [(700.0, 710.0)]) == (64, 32, 8)  # never fewer than trained
    fine = {"trained_relative_spacing": {"median": rho / 10}}
    assert default_planes((64, 32, 8), fine, [(200.0, 1800.0)])[0] == 256  # capped
    assert default_planes((64, 32, 8), {}, [(1.0, 1e6)]) == (64, 32, 8)  # old cards: as trained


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
