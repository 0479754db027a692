"""Mesh builders and crease normals against known answers."""

from __future__ import annotations

import numpy as np

from ramvsnet.synth import meshes


def test_crease_normals_of_a_box_are_its_face_normals() -> None:
    part = meshes.box(2.0, 3.0, 4.0)
    corner = meshes.crease_normals(part.vertices, part.triangles)
    face, _ = meshes.face_normals(part.vertices, part.triangles)
    np.testing.assert_allclose(corner, np.repeat(face[:, None], 3, axis=1), atol=1e-6)
    # Outward: the face normal points away from the box centre.
    centre = part.vertices.mean(axis=0)
    centroids = part.vertices[part.triangles].mean(axis=1)
    assert np.all(np.einsum("ij,ij->i", face, centroids - centre) > 0)


def test_crease_normals_of_a_sphere_are_smooth_and_radial() -> None:
    part = meshes.sphere(10.0, 24)
    corner = meshes.crease_normals(part.vertices, part.triangles)
    radial = part.vertices[part.triangles] / 10.0
    cos = np.einsum("tkc,tkc->tk", corner, radial)
    assert cos.min() > 0.995


def test_open_cup_has_no_top_but_keeps_the_bottom() -> None:
    part = meshes.open_cup(5.0, 8.0)
    z = part.vertices[part.triangles][..., 2]
    assert not np.any(np.all(np.isclose(z, 8.0), axis=1))
    assert np.any(np.all(np.isclose(z, 0.0), axis=1))


def test_disc_ground_cells_are_shared_by_the_two_triangles_of_a_cell() -> None:
    ground, cells = meshes.disc_ground(100.0, rings=4, segments=8)
    assert len(cells) == len(ground.triangles)
    centroids = ground.vertices[ground.triangles].mean(axis=1)
    radius = np.linalg.norm(centroids[:, :2], axis=1)
    # Every triangle's centroid lies in the ring of its cell.
    assert np.all(np.abs(radius - cells[:, 0]) <= 100.0 / 4)
    _, counts = np.unique(np.round(cells, 6), axis=0, return_counts=True)
    assert set(counts.tolist()) <= {1, 2}


def test_blob_is_deterministic_and_displaced() -> None:
    a = meshes.blob(50.0, np.random.default_rng(3))
    b = meshes.blob(50.0, np.random.default_rng(3))
    np.testing.assert_array_equal(a.vertices, b.vertices)
    r = np.linalg.norm(a.vertices, axis=1)
    assert r.min() < 48.0 and r.max() > 52.0 and r.max() < 50.0 * 1.3
