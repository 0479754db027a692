"""The pipeline API (``ramvsnet.pipeline``): each step returns its dataclass and writes what its command writes;
each config refuses an impossible value with InputError naming the option."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from ramvsnet.cli import main
from ramvsnet.errors import InputError
from ramvsnet.inference.run_folder import RunFolder
from ramvsnet.models.cascade import CascadeMVSNet
from ramvsnet.models.config import ModelConfig
from ramvsnet.models.weights import save_weights
from ramvsnet.pipeline import (
    EvalConfig,
    EvalResult,
    FuseConfig,
    FuseResult,
    InferConfig,
    InferResult,
    MeshConfig,
    MeshResult,
    evaluate,
    fuse,
    infer,
    mesh,
)
from ramvsnet.pointcloud.ply import read_points
from tests.pointcloud.sphere_rig import make_rig, write_run, write_sphere_scene


def _files(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*") if p.is_file())


@pytest.fixture(scope="module")
def tiny_weights(tmp_path_factory: pytest.TempPathFactory) -> Path:
    torch.manual_seed(0)
    model = CascadeMVSNet(ModelConfig.ramvsnet(num_hypotheses=(8, 4, 4)))
    return save_weights(model, tmp_path_factory.mktemp("weights") / "tiny.safetensors", {"note": "untrained"})


@pytest.fixture(scope="module")
def sphere(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(run folder with volumes, its GT scene with gt/points.ply and gt/mesh.ply)."""
    root = tmp_path_factory.mktemp("sphere")
    rig = make_rig(4, 32, 40)
    scene = write_sphere_scene(root / "scene", rig)
    return write_run(root / "run", rig, volumes=True, scene=str(scene)), scene


def test_infer_returns_its_result_and_writes_what_the_command_writes(plane_scene: Path, tiny_weights: Path,
                                                                     tmp_path: Path) -> None:
    config = InferConfig(weights=tiny_weights, num_views=3, save_volumes=True, precision="fp32", device="cpu",
                         progress=False)
    result = infer(plane_scene, tmp_path / "api", config)
    assert isinstance(result, InferResult) and result.path == tmp_path / "api" and result.weights == tiny_weights
    assert result.info.view_ids == [0, 1, 2] and result.info.size == (64, 80)
    assert main(["infer", str(plane_scene), "--out", str(tmp_path / "cli"), "--weights", str(tiny_weights),
                 "--views", "3", "--save-volumes", "--precision", "fp32", "--device", "cpu", "--quiet"]) == 0
    assert _files(tmp_path / "api") == _files(tmp_path / "cli")
    api, cli = RunFolder.open(tmp_path / "api"), RunFolder.open(tmp_path / "cli")
    for view in result.info.view_ids:
        np.testing.assert_array_equal(api.read_depth(view), cli.read_depth(view))
    with pytest.raises(InputError, match="already exists"):
        infer(plane_scene, tmp_path / "api", config)
    # evaluate on the real run: the scene is the one run.json names, depth metrics against its GT depth
    metrics = evaluate(tmp_path / "api")
    assert metrics.depth is not None and metrics.points_dtu is None and metrics.theta_ablation is None
    assert json.loads((tmp_path / "api" / "metrics.json").read_text()) == metrics.to_dict()


def test_evaluate_scores_a_one_view_run(plane_scene: Path, tiny_weights: Path, tmp_path: Path) -> None:
    # `infer --only ID` writes a run of one reference view: nothing is fused, and its depth is scored
    config = InferConfig(weights=tiny_weights, num_views=3, views=[1], save_volumes=True, precision="fp32",
                         device="cpu", progress=False)
    run = infer(plane_scene, tmp_path / "one", config).path
    metrics = evaluate(run)
    assert metrics.depth is not None and metrics.depth.all.pixels > 0
    assert metrics.stages is not None and len(metrics.stages) == 3
    assert main(["eval", str(run), "--quiet"]) == 0
    from workbench.recording.recorder import record_run

    notes = record_run(run, tmp_path / "one.rrd").notes  # and the recording does not send the user to `fuse`
    assert notes == ["no fused points (points.ply; a run of one view has none)",
                     "no mesh (mesh.ply; a run of one view has none)"]


def test_fuse_mesh_evaluate_write_what_the_commands_write(sphere: tuple[Path, Path], tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    run, scene = sphere
    api, cli = shutil.copytree(run, tmp_path / "api"), shutil.copytree(run, tmp_path / "cli")

    fused = fuse(api, FuseConfig(min_views=2, progress=False))
    assert isinstance(fused, FuseResult) and fused.path == api / "points.ply" and fused.view_ids == [0, 1, 2, 3]
    assert main(["fuse", str(cli), "--min-views", "2", "--quiet"]) == 0
    np.testing.assert_array_equal(read_points(api / "points.ply"), read_points(cli / "points.ply"))
    assert len(fused.cloud.points) == len(read_points(api / "points.ply")) > 100

    meshed = mesh(api, MeshConfig(voxel=4.0, progress=False))
    assert isinstance(meshed, MeshResult) and meshed.path == api / "mesh.ply"
    assert meshed.tsdf_path == api / "mesh_tsdf.ply" and meshed.tsdf is not None
    assert meshed.grid.voxel == pytest.approx(4.0) and meshed.sdf_scale_planes == 10.0  # run.json has no τ
    assert meshed.truncation == pytest.approx(meshed.spacing * 8 / 2)  # 8 planes in the rig's volumes
    assert main(["mesh", str(cli), "--voxel", "4", "--quiet"]) == 0
    assert (api / "mesh.ply").read_bytes() == (cli / "mesh.ply").read_bytes()

    result = evaluate(api, EvalConfig(gt=scene, thetas=(0.1, 1.0)))
    assert isinstance(result, EvalResult) and result.path == api / "metrics.json"
    assert [row.theta for row in result.theta_ablation] == [0.1, 1.0]
    assert result.points_dtu is not None and result.mesh is not None and result.mesh_tsdf is not None
    capsys.readouterr()
    assert main(["eval", str(cli), "--gt", str(scene), "--theta", "0.1,1.0"]) == 0
    printed = json.loads(capsys.readouterr().out)
    ours = result.to_dict()
    assert list(ours) == list(printed) == ["run", "scene", "depth", "stages", "distance_surface", "visibility",
                                           "points_dtu", "points_tanks", "mesh", "mesh_tsdf", "theta_ablation"]
    assert ours["distance_surface"]["views"] == 4 and ours["distance_surface"]["median_ae"] < 0.05
    assert ours.pop("run") == str(api) and printed.pop("run") == str(cli)
    assert ours == printed
    assert json.loads((api / "metrics.json").read_text())["points_dtu"] == printed["points_dtu"]


def test_evaluate_writes_undefined_means_as_null(sphere: tuple[Path, Path], tmp_path: Path) -> None:
    run = shutil.copytree(sphere[0], tmp_path / "run")
    fuse(run, FuseConfig(min_views=2, progress=False))
    result = evaluate(run, EvalConfig(max_dist=1e-9))
    assert "points_dtu.accuracy" in result.undefined
    assert result.to_dict()["points_dtu"]["accuracy"] is None and np.isnan(result.points_dtu.accuracy)


BAD_CONFIGS = [
    (lambda: InferConfig(num_views=1), "--views"),
    (lambda: InferConfig(theta=0.0), "--theta"),
    (lambda: InferConfig(planes=(1, 4, 4)), "--planes"),
    (lambda: InferConfig(views=(0, 0)), "--only"),
    (lambda: InferConfig(device="tpu"), "--device"),
    (lambda: InferConfig(model="mvsnet"), "--model"),
    (lambda: InferConfig(precision="fp8"), "--precision"),
    (lambda: InferConfig(stage_memory_mb=0.0), "--stage-memory-mb"),
    (lambda: FuseConfig(theta=float("nan")), "--theta"),
    (lambda: FuseConfig(min_confidence=1.5), "--conf"),
    (lambda: FuseConfig(min_views=0), "--min-views"),
    (lambda: FuseConfig(max_reproj_px=float("inf")), "--reproj"),
    (lambda: FuseConfig(max_rel_depth=float("nan")), "--rel-depth"),
    (lambda: MeshConfig(voxel=0.0), "--voxel"),
    (lambda: MeshConfig(max_voxels=0), "--max-voxels"),
    (lambda: MeshConfig(max_voxels=10**13), "--max-voxels"),
    (lambda: MeshConfig(smooth=-0.5), "--smooth"),
    (lambda: MeshConfig(distance="truth"), "--distance"),
    (lambda: MeshConfig(smooth=float("nan")), "--smooth"),
    (lambda: EvalConfig(tau=-1.0), "--tau"),
    (lambda: EvalConfig(downsample=float("nan")), "--downsample"),
    (lambda: EvalConfig(ground_plane=(0.0, 0.0, 0.0, 1.0)), "--ground-plane"),
    (lambda: EvalConfig(thetas=(0.1, 2.0)), "--theta"),
]


@pytest.mark.parametrize(("build", "option"), BAD_CONFIGS, ids=[f"{i}-{o}" for i, (_, o) in enumerate(BAD_CONFIGS)])
def test_config_refuses_what_the_command_refuses(build, option: str) -> None:
    with pytest.raises(InputError) as error:
        build()
    assert error.value.source == option


def test_infer_config_is_the_runners_config_plus_the_command_options() -> None:
    """One definition of the runner's options: InferConfig derives from InferenceConfig."""
    import dataclasses

    from ramvsnet.inference.runner import InferenceConfig

    config = InferConfig(num_views=3, theta=0.5, planes=[8, 4, 4], views=[2, 0])
    assert isinstance(config, InferenceConfig)
    runner_fields = {f.name for f in dataclasses.fields(InferenceConfig)}
    own = {f.name for f in dataclasses.fields(InferConfig)} - runner_fields
    assert own == {"model", "weights", "device", "overwrite"}
    assert config.planes == (8, 4, 4) and config.views == (2, 0)


def test_infer_loads_weights_once_and_restores_the_network(plane_scene: Path, tiny_weights: Path, tmp_path: Path,
                                                           monkeypatch: pytest.MonkeyPatch) -> None:
    """Repeated infer calls on one weights file load it once (cached by path and digest); an override of one run
    (fusion stages, planes) does not leak into the next; a passed Predictor runs without loading."""
    import ramvsnet
    import ramvsnet.models.weights as weights_module
    from ramvsnet.pipeline import infer_step

    loads: list[Path] = []
    real_load = weights_module.load_model

    def counting_load(path, *args, **kwargs):
        loads.append(Path(path))
        return real_load(path, *args, **kwargs)

    monkeypatch.setattr(infer_step, "_LOADED", {})
    monkeypatch.setattr(weights_module, "load_model", counting_load)
    base = dict(weights=tiny_weights, num_views=3, precision="fp32", device="cpu", progress=False)
    first = infer(plane_scene, tmp_path / "a", InferConfig(**base))
    infer(plane_scene, tmp_path / "b", InferConfig(**base, fusion_stages="all", planes=(16, 4, 4)))
    third = infer(plane_scene, tmp_path / "c", InferConfig(**base))
    assert loads == [tiny_weights]
    assert third.info.model_config == first.info.model_config
    a, b, c = (RunFolder.open(tmp_path / n) for n in "abc")
    assert b.info().model_config["fusion_stages"] == "all" and b.info().model_config["num_hypotheses"] == [16, 4, 4]
    for view in first.info.view_ids:
        np.testing.assert_array_equal(a.read_depth(view), c.read_depth(view))

    predictor = ramvsnet.load(tiny_weights, device="cpu")
    loads.clear()
    given = infer(plane_scene, tmp_path / "p", InferConfig(**base, fusion_stages="all"), predictor=predictor)
    assert loads == [] and given.weights == tiny_weights and given.info.weights_sha256 == first.info.weights_sha256
    assert predictor.model.config == predictor.config  # restored after the run
    infer(plane_scene, tmp_path / "d", InferConfig(**base, fusion_stages="all"))  # the same run, cached weights
    p, d = RunFolder.open(tmp_path / "p"), RunFolder.open(tmp_path / "d")
    assert p.info().model_config == d.info().model_config
    for view in first.info.view_ids:
        np.testing.assert_array_equal(p.read_depth(view), d.read_depth(view))
    unrecorded = ramvsnet.Predictor(predictor.model)
    with pytest.raises(InputError, match="predictor"):
        infer(plane_scene, tmp_path / "q", InferConfig(**base), predictor=unrecorded)
