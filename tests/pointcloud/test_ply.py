"""PLY point clouds written from one buffer read back exactly through trimesh and open3d."""

from __future__ import annotations

import numpy as np
import pytest

from ramvsnet.errors import InputError
from ramvsnet.pointcloud.ply import read_points, write_points


def _points(n: int = 1000, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.normal(size=(n, 3)).astype(np.float32) * 100, rng.integers(0, 256, (n, 3), dtype=np.uint8)


def test_points_and_colours_round_trip_through_trimesh(tmp_path):
    import trimesh

    points, colors = _points()
    path = tmp_path / "points.ply"
    write_points(path, points, colors)
    cloud = trimesh.load(path, process=False)
    np.testing.assert_array_equal(np.asarray(cloud.vertices, np.float32), points)
    np.testing.assert_array_equal(np.asarray(cloud.colors)[:, :3], colors)
    np.testing.assert_array_equal(read_points(path), points.astype(np.float64))
    assert not list(tmp_path.glob(".*tmp*")), "no temporary file left"


def test_open3d_reads_the_same_cloud(tmp_path):
    o3d = pytest.importorskip("open3d")
    points, colors = _points(257, seed=1)
    path = tmp_path / "points.ply"
    write_points(path, points, colors)
    cloud = o3d.io.read_point_cloud(str(path))
    np.testing.assert_allclose(np.asarray(cloud.points), points, rtol=0, atol=0)
    np.testing.assert_allclose(np.asarray(cloud.colors) * 255, colors, atol=1e-3)


def test_without_colours_and_empty(tmp_path):
    points, _ = _points(5)
    write_points(tmp_path / "a.ply", points)
    np.testing.assert_array_equal(read_points(tmp_path / "a.ply"), points.astype(np.float64))
    write_points(tmp_path / "empty.ply", np.zeros((0, 3)), np.zeros((0, 3), np.uint8))
    assert (tmp_path / "empty.ply").read_bytes().startswith(b"ply\nformat binary_little_endian 1.0\nelement vertex 0")


def test_mismatched_colours_write_nothing(tmp_path):
    points, colors = _points(10)
    with pytest.raises(ValueError):
        write_points(tmp_path / "bad.ply", points, colors[:5])
    assert not list(tmp_path.iterdir())


def test_read_points_refuses_a_missing_file(tmp_path):
    with pytest.raises(InputError):
        read_points(tmp_path / "none.ply")
