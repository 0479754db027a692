"""An analytic sphere distance volume seen from a few views integrates into a mesh near the sphere."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from ramvsnet.cli import main
from ramvsnet.meshing.distance_integration import integrate_distance_volumes, median_of_observed
from ramvsnet.meshing.surface import extract_surface
from ramvsnet.meshing.voxel_grid import grid_around
from tests.pointcloud.sphere_rig import SPHERE_RADIUS, make_rig, sphere_volumes, write_run


def test_sphere_volumes_mesh_near_sphere() -> None:
    rig = make_rig(6, 40, 48, arc=2 * np.pi * 5 / 6)
    volumes = [sphere_volumes(rig, i) for i in range(6)]
    grid = grid_around(np.array([[-110.0] * 3, [110.0] * 3]), 5.0, 0.0, 10**6)
    distance = integrate_distance_volumes(volumes, rig.intrinsics, rig.extrinsics, grid, truncation=8.0)
    mesh = extract_surface(distance)
    radius = np.linalg.norm(mesh.vertices, axis=1)
    assert len(mesh.faces) > 500
    assert np.median(np.abs(radius - SPHERE_RADIUS)) < 2.0  # below half a voxel


def test_mesh_command(tmp_path, capsys) -> None:
    run = write_run(tmp_path / "run", make_rig(4, 32, 40), volumes=True)
    assert main(["mesh", str(run), "--voxel", "4", "--quiet"]) == 0
    assert (run / "mesh.ply").is_file() and (run / "mesh_tsdf.ply").is_file()
    run2 = write_run(tmp_path / "run2", make_rig(3, 24, 32))
    assert main(["mesh", str(run2), "--quiet"]) == 2
    assert "--save-volumes" in capsys.readouterr().err


@pytest.mark.parametrize("facing", [1.0, -1.0])
def test_no_false_surface_where_observed_meets_unobserved(facing: float) -> None:
    """A plane at x = 5 voxels, observed only on the side where it is negative out to 3 voxels from the plane (the
    far end of the views' windows): the negative band meets unobserved (filled +truncation) voxels there, and that
    boundary must not become a second surface, whichever way the plane faces (scikit-image's mask alone only
    guards one orientation)."""
    from ramvsnet.meshing.distance_integration import DistanceGrid
    from ramvsnet.meshing.surface import extract_surface
    from ramvsnet.meshing.voxel_grid import VoxelGrid

    shape = (16, 6, 6)
    x = np.arange(shape[0], dtype=np.float32)[:, None, None] * np.ones(shape, np.float32)
    distance = np.clip(2.0 * facing * (5 - x), -6, 6)
    weight = ((x <= 8) if facing > 0 else (x >= 2)).astype(np.float32)
    grid = VoxelGrid(origin=np.array([10.0, 0.0, 0.0]), voxel=2.0, shape=shape)
    mesh = extract_surface(DistanceGrid(grid=grid, distance=distance, weight=weight, truncation=6.0))
    assert len(mesh.faces) > 0
    np.testing.assert_allclose(mesh.vertices[:, 0], 10.0 + 2.0 * 5, atol=1e-4)  # only the true plane
    assert mesh.faces.max() == len(mesh.vertices) - 1  # no unused vertices


@pytest.mark.parametrize("tau", [4.0, 10.0])
def test_mesh_reads_tau_from_the_runs_model_config(tmp_path, monkeypatch, tau) -> None:
    """τ (ModelConfig.sdf_scale_planes) fixes what S means; mesh takes it from run.json, so a non-default τ
    reaches the integration (it used to look for it where it never was and always used 10)."""
    import json

    import ramvsnet.meshing.distance_integration as integration

    run = write_run(tmp_path / "run", make_rig(4, 32, 40), volumes=True)
    info = json.loads((run / "run.json").read_text())
    info["model_config"] = {**info.get("model_config", {}), "sdf_scale_planes": tau}
    (run / "run.json").write_text(json.dumps(info))
    seen = []
    real = integration.integrate_distance_volumes

    def spy(*args, **kwargs):
        seen.append(args[5])
        return real(*args, **kwargs)

    monkeypatch.setattr(integration, "integrate_distance_volumes", spy)
    assert main(["mesh", str(run), "--voxel", "4", "--quiet", "--no-tsdf"]) == 0
    assert seen == [tau]


@pytest.mark.parametrize("near_end", [96.0, 99.0])
def test_distance_outside_the_window_continues_the_window(near_end: float) -> None:
    """One view straight at a plane at depth 100 with exact S on a window of 8 planes (1 unit apart) starting at
    ``near_end``: along the optical axis the integrated distance is the plane's 100 − z wherever the view observes
    it, clipped to ±truncation: in front of the window (not a flat +truncation, which would move the average's zero
    crossing when other views' windows sit elsewhere), inside it, and in a band behind the surface down to
    −truncation; further back is unobserved."""
    from ramvsnet.inference.run_folder import StageVolumes
    from ramvsnet.meshing.voxel_grid import VoxelGrid

    planes, tau, truncation, h, w = 8, 10.0, 6.0, 4, 4
    depths = near_end + np.arange(planes, dtype=np.float64)
    hypotheses = np.broadcast_to(depths[:, None, None], (planes, h, w)).astype(np.float32)
    sdf = np.tanh((100.0 - hypotheses) / tau).astype(np.float32)
    volumes = [StageVolumes(prob=np.full_like(sdf, 1 / planes), sdf=sdf, hypotheses=hypotheses)]
    intrinsics = np.array([[[10.0, 0.0, 1.5], [0.0, 10.0, 1.5], [0.0, 0.0, 1.0]]])
    grid = VoxelGrid(origin=np.array([0.0, 0.0, 85.0]), voxel=0.5, shape=(1, 1, 61))  # z = 85 … 115
    result = integrate_distance_volumes(volumes, intrinsics, np.eye(4)[None], grid, truncation, tau)
    z = 85.0 + 0.5 * np.arange(61)
    distance, observed = result.distance.reshape(-1), result.weight.reshape(-1) > 0
    np.testing.assert_array_equal(observed, (z < 100.0 + truncation) | (z <= depths[-1]))  # the window: always
    expected = np.clip(100.0 - z, -truncation, truncation)
    np.testing.assert_allclose(distance[observed], expected[observed], atol=0.02)  # S linear between planes


def test_chunks_do_not_change_the_distances() -> None:
    """The integration runs a chunk of voxels at a time; the chunk size sets the working memory only, so chunks
    of 1000 voxels (many, the last one short) give the grid one chunk gives."""
    rig = make_rig(4, 32, 40, arc=np.pi)
    volumes = [sphere_volumes(rig, i) for i in range(4)]
    grid = grid_around(np.array([[-110.0] * 3, [110.0] * 3]), 9.0, 0.0, 10**6)
    assert grid.count % 1000 != 0
    whole = integrate_distance_volumes(volumes, rig.intrinsics, rig.extrinsics, grid, 12.0, chunk_voxels=10**7)
    chunked = integrate_distance_volumes(volumes, rig.intrinsics, rig.extrinsics, grid, 12.0, chunk_voxels=1000)
    assert whole.distance.dtype == np.float32 and whole.distance.shape == grid.shape
    assert (whole.weight > 0).mean() > 0.5 and (whole.weight == 0).any()
    np.testing.assert_array_equal(chunked.distance, whole.distance)
    np.testing.assert_array_equal(chunked.weight, whole.weight)


def test_voxel_centres_of_a_chunk_are_those_of_the_whole_grid() -> None:
    from ramvsnet.meshing.voxel_grid import VoxelGrid

    grid = VoxelGrid(origin=np.array([-3.0, 10.0, 500.0]), voxel=0.5, shape=(3, 4, 5))
    every = grid.centres()
    assert every.shape == (60, 3) and every.dtype == np.float64
    np.testing.assert_array_equal(every[7], [-3.0, 10.0 + 0.5 * 1, 500.0 + 0.5 * 2])  # (0, 1, 2): k fastest
    np.testing.assert_array_equal(grid.centres(17, 41), every[17:41])
    assert grid.centres(55, 999).shape == (5, 3)


def test_mesh_refuses_a_grid_this_machine_cannot_hold(tmp_path, monkeypatch, capsys) -> None:
    """The memory estimate is checked once the grid is known (the TSDF's open3d cube is max(X, Y, Z)³ voxels):
    too little memory gives one line naming --max-voxels, exit 2, and no mesh file."""
    import ramvsnet.pipeline.mesh_step as mesh_step

    run = write_run(tmp_path / "run", make_rig(4, 32, 40), volumes=True)
    monkeypatch.setattr(mesh_step, "_physical_memory", lambda: mesh_step.BASE_BYTES + 1000)
    assert main(["mesh", str(run), "--voxel", "4", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "--max-voxels" in err and "GiB" in err and len(err.strip().splitlines()) == 1
    assert not (run / "mesh.ply").exists() and not (run / "mesh_tsdf.ply").exists()


def test_plan_mesh_is_the_grid_and_estimate_mesh_uses(tmp_path) -> None:
    """``plan_mesh`` (what the mesh benchmark reads its estimate from) sizes the same grid that ``mesh`` meshes,
    and its memory figure is ``mesh_memory`` of that grid, with the TSDF cube only when asked for."""
    from ramvsnet.pipeline.mesh_step import MeshConfig, mesh, mesh_memory, plan_mesh

    run = write_run(tmp_path / "run", make_rig(4, 32, 40), volumes=True)
    config = MeshConfig(voxel=4.0, progress=False)
    plan = plan_mesh(run, config)
    result = mesh(run, config)
    assert plan.grid.shape == result.grid.shape and plan.grid.voxel == result.grid.voxel
    np.testing.assert_array_equal(plan.grid.origin, result.grid.origin)
    assert (plan.spacing, plan.truncation) == (result.spacing, result.truncation)
    assert plan.memory_bytes == mesh_memory(plan.grid, tsdf=True)
    no_tsdf = plan_mesh(run, MeshConfig(voxel=4.0, tsdf=False, progress=False))
    assert no_tsdf.memory_bytes == mesh_memory(plan.grid, tsdf=False) < plan.memory_bytes


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 7), st.integers(1, 9), st.integers(0, 2**31 - 1))
def test_median_of_observed_is_numpys_median_of_the_observed(views: int, voxels: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    values = rng.normal(size=(views, voxels)).astype(np.float32)
    used = rng.random((views, voxels)) < 0.6
    middle, count = median_of_observed(torch.from_numpy(values), torch.from_numpy(used))
    np.testing.assert_array_equal(count.numpy(), used.sum(0))
    for j in range(voxels):
        expected = np.median(values[used[:, j], j]) if used[:, j].any() else 0.0
        assert middle[j].item() == pytest.approx(float(expected), abs=1e-6)


def _plane_view(plane: float, near_end: float = 96.0) -> tuple:
    """One 4×4 view straight down the z axis at a plane at depth ``plane``, exact S on 8 planes 1 unit apart from
    ``near_end``: (StageVolumes, intrinsics (3, 3), extrinsics (4, 4))."""
    from ramvsnet.inference.run_folder import StageVolumes

    depths = near_end + np.arange(8, dtype=np.float64)
    hypotheses = np.broadcast_to(depths[:, None, None], (8, 4, 4)).astype(np.float32)
    sdf = np.tanh((plane - hypotheses) / 10.0).astype(np.float32)
    return (StageVolumes(prob=np.full_like(sdf, 1 / 8), sdf=sdf, hypotheses=hypotheses),
            np.array([[10.0, 0.0, 1.5], [0.0, 10.0, 1.5], [0.0, 0.0, 1.0]]), np.eye(4))


def test_one_wrong_view_moves_the_median_not_at_all_and_the_mean_by_a_quarter() -> None:
    """Three views put the plane at depth 100 and a fourth, gone wrong, at 102: along the axis the median (of four:
    the two middle values, both the agreeing views') is 100 − z, the mean 100 − z + 2/4, so the mean's surface
    moves half a unit back and the median's stays."""
    from ramvsnet.meshing.voxel_grid import VoxelGrid

    views = [_plane_view(100.0), _plane_view(100.0), _plane_view(100.0), _plane_view(102.0)]
    volumes = [v for v, _, _ in views]
    intrinsics = np.stack([k for _, k, _ in views])
    extrinsics = np.stack([e for _, _, e in views])
    grid = VoxelGrid(origin=np.array([0.0, 0.0, 97.0]), voxel=0.25, shape=(1, 1, 25))  # z = 97 … 103
    z = 97.0 + 0.25 * np.arange(25)
    median = integrate_distance_volumes(volumes, intrinsics, extrinsics, grid, 6.0, 10.0)
    mean = integrate_distance_volumes(volumes, intrinsics, extrinsics, grid, 6.0, 10.0, aggregate="mean")
    assert (median.weight == 4).all() and (mean.weight == 4).all()
    np.testing.assert_allclose(median.distance.reshape(-1), 100.0 - z, atol=0.02)
    np.testing.assert_allclose(mean.distance.reshape(-1), 100.0 - z + 0.5, atol=0.02)
    with pytest.raises(ValueError, match="aggregate"):
        integrate_distance_volumes(volumes, intrinsics, extrinsics, grid, 6.0, 10.0, aggregate="max")


def test_median_chunks_do_not_change_the_distances() -> None:
    rig = make_rig(5, 32, 40, arc=np.pi)
    volumes = [sphere_volumes(rig, i) for i in range(5)]
    grid = grid_around(np.array([[-110.0] * 3, [110.0] * 3]), 9.0, 0.0, 10**6)
    whole = integrate_distance_volumes(volumes, rig.intrinsics, rig.extrinsics, grid, 12.0, chunk_voxels=10**7)
    chunked = integrate_distance_volumes(volumes, rig.intrinsics, rig.extrinsics, grid, 12.0, chunk_voxels=777)
    np.testing.assert_array_equal(chunked.distance, whole.distance)
    np.testing.assert_array_equal(chunked.weight, whole.weight)


def test_mesh_command_aggregate_option(tmp_path, capsys) -> None:
    run = write_run(tmp_path / "run", make_rig(4, 32, 40), volumes=True)
    assert main(["mesh", str(run), "--voxel", "4", "--quiet", "--no-tsdf", "--aggregate", "mean"]) == 0
    assert (run / "mesh.ply").is_file()
    with pytest.raises(SystemExit) as exit_info:
        main(["mesh", str(run), "--aggregate", "max"])
    assert exit_info.value.code == 2
    assert "--aggregate" in capsys.readouterr().err
