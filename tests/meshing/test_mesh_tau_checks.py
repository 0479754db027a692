"""run.json's ``model_config.sdf_scale_planes`` (τ) is checked before ``mesh`` reads any volume: a positive finite
number, or one line naming run.json and the field (exit 2). A missing τ keeps the default."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from ramvsnet.cli import main
from ramvsnet.errors import InputError
from ramvsnet.pipeline.mesh_step import distance_scales, sdf_scale_planes
from tests.pointcloud.sphere_rig import make_rig, sphere_volumes, write_run

BAD_TAUS = {"text": "ten", "null": None, "list": [10], "negative": -10, "zero": 0, "infinite": math.inf,
            "bool": True, "numeric text": "10"}


def _run_with_tau(root: Path, **model_config: object) -> Path:
    run = write_run(root, make_rig(4, 32, 40), volumes=True)
    info = json.loads((run / "run.json").read_text())
    info["model_config"] = model_config
    (run / "run.json").write_text(json.dumps(info))
    return run


@pytest.mark.parametrize("name", list(BAD_TAUS))
def test_bad_tau_is_one_line_naming_run_json(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                             capsys: pytest.CaptureFixture[str], name: str) -> None:
    from ramvsnet.inference.run_folder import RunFolder

    run = _run_with_tau(tmp_path / "run", sdf_scale_planes=BAD_TAUS[name])
    read: list[int] = []
    real = RunFolder.read_volumes
    monkeypatch.setattr(RunFolder, "read_volumes", lambda self, view, **kw: read.append(view) or real(self, view, **kw))
    capsys.readouterr()
    assert main(["mesh", str(run), "--quiet", "--no-tsdf"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"ramvsnet mesh: error: {run / 'run.json'}: model_config.sdf_scale_planes: must be a "
                          "positive number") and len(err.strip().splitlines()) == 1, err
    assert read == [] and not (run / "mesh.ply").exists()  # refused before any volume was read


@pytest.mark.parametrize("model_config, tau", [({}, 10.0), ({"sdf_scale_planes": 4}, 4.0),
                                               ({"sdf_scale_planes": 2.5}, 2.5), ([], 10.0)])
def test_good_or_missing_tau(model_config: object, tau: float) -> None:
    assert sdf_scale_planes(model_config) == tau


@pytest.mark.parametrize("name", list(BAD_TAUS))
def test_distance_scales_checks_tau(name: str) -> None:
    stages = [sphere_volumes(make_rig(2, 16, 20), 0)]
    with pytest.raises(InputError) as caught:
        distance_scales(stages, {"sdf_scale_planes": BAD_TAUS[name]}, "somewhere/run.json")
    assert (caught.value.source, caught.value.field) == ("somewhere/run.json", "model_config.sdf_scale_planes")
