"""Meshing a run's depth maps through the distance integrator (ramvsnet.meshing.depth_distance, mesh --distance)."""

from __future__ import annotations

import numpy as np
import trimesh

from ramvsnet.cli import main
from ramvsnet.inference.run_folder import StageVolumes, read_volumes, write_volumes
from ramvsnet.meshing.depth_distance import depth_distance_volumes
from tests.meshing.test_distance_integration import _plane_view
from tests.pointcloud.sphere_rig import SPHERE_RADIUS, make_rig, write_run


def test_a_depth_map_implies_the_distances_of_its_surface() -> None:
    """A view whose exact S puts a plane at depth 100 (τ = 10 spacings of 1): the S its depth map of 100 implies is
    the same volume; pixels nearer or farther move every plane's S the same way."""
    exact, _, _ = _plane_view(100.0)
    implied = depth_distance_volumes(exact, np.full((4, 4), 100.0, np.float32), 10.0)
    np.testing.assert_allclose(implied.sdf, exact.sdf, atol=1e-6)
    assert implied.hypotheses is exact.hypotheses and implied.prob is exact.prob
    nearer = depth_distance_volumes(exact, np.full((4, 4), 99.0, np.float32), 10.0)
    assert (nearer.sdf < implied.sdf).all()


def test_a_run_without_distance_volumes_is_meshed_from_its_depth(tmp_path, capsys) -> None:
    """A casmvsnet-like run (volumes without S): the default refuses it in one line that names the way out;
    ``--distance depth`` meshes its depth maps, here the exact sphere, to within half a voxel of the sphere."""
    run = write_run(tmp_path / "run", make_rig(4, 32, 40), volumes=True)
    for view in range(4):
        path = run / "volumes" / f"{view:08d}.npz"
        stage = read_volumes(path)[-1]
        write_volumes(path, [StageVolumes(prob=stage.prob, sdf=None, hypotheses=stage.hypotheses)],
                      dtype=np.float32)
    assert main(["mesh", str(run), "--voxel", "4", "--quiet", "--no-tsdf"]) == 2
    err = capsys.readouterr().err
    assert "--distance depth" in err and len(err.strip().splitlines()) == 1
    assert not (run / "mesh.ply").exists()
    assert main(["mesh", str(run), "--voxel", "4", "--quiet", "--no-tsdf", "--distance", "depth"]) == 0
    vertices = trimesh.load(run / "mesh.ply", process=False).vertices
    assert len(vertices) > 200
    assert np.median(np.abs(np.linalg.norm(vertices, axis=1) - SPHERE_RADIUS)) < 2.0
