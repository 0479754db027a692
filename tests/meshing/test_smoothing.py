"""Smoothing an integrated distance grid over its observed voxels (ramvsnet.meshing.smoothing)."""

from __future__ import annotations

import numpy as np
import pytest

from ramvsnet.cli import main
from ramvsnet.meshing.distance_integration import DistanceGrid
from ramvsnet.meshing.smoothing import smooth_distance
from ramvsnet.meshing.surface import extract_surface
from ramvsnet.meshing.voxel_grid import VoxelGrid
from tests.pointcloud.sphere_rig import make_rig, write_run

SHAPE = (24, 20, 20)


def _plane_grid(distance: np.ndarray, weight: np.ndarray) -> DistanceGrid:
    return DistanceGrid(grid=VoxelGrid(origin=np.zeros(3), voxel=1.0, shape=SHAPE), distance=distance,
                        weight=weight, truncation=6.0)


def _plane_distance() -> np.ndarray:
    """An oblique plane's exact signed distance, clipped far from it: linear within the truncation band."""
    x, y, z = np.meshgrid(*(np.arange(n, dtype=np.float64) for n in SHAPE), indexing="ij")
    normal = np.array([0.8, 0.36, 0.48])
    return np.clip((x * normal[0] + y * normal[1] + z * normal[2] - 14.0) / np.linalg.norm(normal), -6, 6)


def test_a_plane_inside_the_observed_voxels_is_left_where_it_is() -> None:
    """A Gaussian keeps a linear field linear: a plane whose truncation band lies well inside the observed voxels
    comes out of marching cubes at the same place, to a hundredth of a voxel."""
    exact = _plane_distance().astype(np.float32)
    grid = _plane_grid(exact, np.ones(SHAPE, np.float32))
    smoothed = smooth_distance(grid, 0.8)
    inner = np.zeros(SHAPE, bool)
    inner[2:-2, 2:-2, 2:-2] = True  # the kernel (radius 2) inside the grid, away from scipy's reflected border
    band = inner & (np.abs(exact) < 3)
    np.testing.assert_allclose(smoothed.distance[band], exact[band], atol=1e-4)

    def inner_vertices(g: DistanceGrid) -> np.ndarray:
        vertices = extract_surface(g).vertices
        keep = ((vertices >= 3) & (vertices <= np.array(SHAPE) - 4)).all(axis=1)
        return vertices[keep][np.lexsort(vertices[keep].T)]

    before, after = inner_vertices(grid), inner_vertices(smoothed)
    assert len(before) > 200 and before.shape == after.shape
    np.testing.assert_allclose(after, before, atol=1e-2)


def test_noise_on_a_plane_is_reduced_and_unobserved_voxels_are_untouched() -> None:
    """Per-voxel noise (0.5 voxels, the kind a nearest-pixel median leaves) on a plane: after smoothing the mesh's
    vertices lie at least twice as close to the plane; unobserved voxels keep their value and do not pull the
    observed ones towards the +truncation fill."""
    rng = np.random.default_rng(7)
    exact = _plane_distance()
    noisy = (exact + rng.normal(0, 0.5, SHAPE)).clip(-6, 6).astype(np.float32)
    weight = np.ones(SHAPE, np.float32)
    weight[:, :, 14:] = 0  # a third of the grid unobserved
    noisy[weight == 0] = 6.0
    grid = _plane_grid(noisy, weight)
    smoothed = smooth_distance(grid, 0.8)
    np.testing.assert_array_equal(smoothed.distance[weight == 0], 6.0)
    np.testing.assert_array_equal(smoothed.weight, weight)
    normal = np.array([0.8, 0.36, 0.48]) / np.linalg.norm([0.8, 0.36, 0.48])

    def plane_error(g: DistanceGrid) -> float:
        vertices = extract_surface(g).vertices.astype(np.float64)
        return float(np.sqrt(np.mean((vertices @ normal - 14.0 / np.linalg.norm([0.8, 0.36, 0.48])) ** 2)))

    assert plane_error(smoothed) < 0.5 * plane_error(grid)
    edge = (weight > 0) & (np.arange(SHAPE[2])[None, None, :] == 13) & (np.abs(exact) < 2)
    # at the observed edge the fill of +6 would pull a plain convolution up by ~1.5 units; normalised, ≤ the noise
    assert np.abs(smoothed.distance[edge] - exact[edge]).mean() < 0.3


def test_zero_sigma_is_the_grid_itself_and_bad_sigmas_are_refused() -> None:
    grid = _plane_grid(_plane_distance().astype(np.float32), np.ones(SHAPE, np.float32))
    assert smooth_distance(grid, 0.0) is grid
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="sigma"):
            smooth_distance(grid, bad)


def test_mesh_command_smooth_option(tmp_path, capsys) -> None:
    """``--smooth 0`` meshes the unsmoothed grid, the default smooths it (another mesh); a bad σ is one line and
    exit 2, naming the option, and writes nothing."""
    import trimesh

    run = write_run(tmp_path / "run", make_rig(4, 32, 40), volumes=True)
    assert main(["mesh", str(run), "--voxel", "4", "--quiet", "--no-tsdf", "--smooth", "0"]) == 0
    plain = trimesh.load(run / "mesh.ply", process=False).vertices
    assert "smoothed σ 0 voxels" in capsys.readouterr().out
    assert main(["mesh", str(run), "--voxel", "4", "--quiet", "--no-tsdf"]) == 0
    assert "smoothed σ 0.55 voxels" in capsys.readouterr().out  # 1.1 of the rig's 2-unit spacings over 4-unit voxels
    smoothed = trimesh.load(run / "mesh.ply", process=False).vertices
    assert plain.shape != smoothed.shape or not np.allclose(plain, smoothed)
    (run / "mesh.ply").unlink()
    for bad in ("-1", "nan", "9"):
        assert main(["mesh", str(run), "--voxel", "4", "--quiet", "--smooth", bad]) == 2
        err = capsys.readouterr().err
        assert "--smooth" in err and len(err.strip().splitlines()) == 1
    assert not (run / "mesh.ply").exists()


def test_the_mesh_is_the_smoothed_integrated_distance(tmp_path) -> None:
    """``mesh`` writes the zero level set of ``smooth_distance(integrated_distance(plan, config), σ)``: the grid
    docs/make_mesh_figure.py shows unsmoothed and smoothed is the one the command meshes."""
    import trimesh

    from ramvsnet.meshing.surface import extract_surface
    from ramvsnet.pipeline.mesh_step import MeshConfig, integrated_distance, mesh, plan_mesh

    run = write_run(tmp_path / "run", make_rig(4, 32, 40), volumes=True)
    config = MeshConfig(voxel=4.0, tsdf=False, progress=False)
    mesh(run, config)
    written = trimesh.load(run / "mesh.ply", process=False)
    plan = plan_mesh(run, config)
    surface = extract_surface(smooth_distance(integrated_distance(plan, config), plan.smooth_voxels(config.smooth)))
    np.testing.assert_allclose(np.asarray(written.vertices), surface.vertices, atol=1e-4)
    np.testing.assert_array_equal(np.asarray(written.faces), surface.faces)


def test_mesh_decompresses_only_the_volumes_it_uses(tmp_path) -> None:
    """``mesh`` reads each view's last-stage hypotheses and S, never its probabilities, and with ``--distance
    depth`` not S either; the mesh is the one meshed from fully read volumes."""
    import trimesh

    from ramvsnet.inference import run_folder
    from ramvsnet.pipeline.mesh_step import MeshConfig, mesh

    run = write_run(tmp_path / "run", make_rig(4, 32, 40), volumes=True)
    real_read, real_volumes = run_folder._read_member, run_folder.RunFolder.read_volumes
    read: list[str] = []

    def counted(path, archive, member):
        read.append(member.filename)
        return real_read(path, archive, member)

    for distance, wanted in (("network", {"sdf", "hypo"}), ("depth", {"hypo"})):
        config = MeshConfig(voxel=4.0, tsdf=False, progress=False, distance=distance)
        read.clear()
        with pytest.MonkeyPatch.context() as patch:
            patch.setattr(run_folder, "_read_member", counted)
            mesh(run, config)
        assert {name.split("_stage")[0] for name in read} == wanted
        selective = trimesh.load(run / "mesh.ply", process=False)
        with pytest.MonkeyPatch.context() as patch:  # every member read, as before
            patch.setattr(run_folder.RunFolder, "read_volumes",
                          lambda self, view, last_only=False, **_: real_volumes(self, view, last_only))
            mesh(run, config)
        full = trimesh.load(run / "mesh.ply", process=False)
        np.testing.assert_array_equal(np.asarray(selective.vertices), np.asarray(full.vertices))


def test_a_grid_too_coarse_for_a_surface_names_the_voxel_options(tmp_path, capsys) -> None:
    """Voxels far coarser than the distance band leave no zero crossing: the one line says which options help."""
    run = write_run(tmp_path / "run", make_rig(4, 32, 40), volumes=True)
    assert main(["mesh", str(run), "--voxel", "1000000", "--quiet", "--no-tsdf"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no zero crossing" in err[0] and "--voxel" in err[0] and "--max-voxels" in err[0], err
    assert not (run / "mesh.ply").exists()
