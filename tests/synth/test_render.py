"""Ray casting and shading against known answers: depth is camera z, pixels are sampled at their centres."""

from __future__ import annotations

import numpy as np

from ramvsnet.synth import meshes
from ramvsnet.synth.layout import Lighting, MaterialTable, SceneGeometry
from ramvsnet.synth.render import SceneRenderer, sample_albedo
from ramvsnet.synth.rig import look_at


def _geometry(part: meshes.Part, texture: int = -1) -> SceneGeometry:
    materials = MaterialTable(
        names=("thing",), texture=np.array([texture], dtype=np.int32), tint=np.full((1, 3), 0.5, np.float32),
        texel_mm=np.ones(1, np.float32), frame=np.eye(3, dtype=np.float32)[None],
        offset=np.zeros((1, 3), np.float32), specular=np.zeros(1, np.float32), shininess=np.full(1, 10, np.float32))
    return SceneGeometry(part.vertices, part.triangles, np.zeros(len(part.triangles), np.int32),
                         meshes.crease_normals(part.vertices, part.triangles), materials, ("thing",))


def _lighting() -> Lighting:
    return Lighting(np.array([0.2], np.float32), np.array([[[0.0, 0.0, 1.0]]], np.float32),
                    np.array([[0.8]], np.float32))


def _camera(centre: np.ndarray, target: np.ndarray, f: float, h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    k = np.array([[f, 0.0, (w - 1) / 2 + 0.3], [0.0, f, (h - 1) / 2 - 0.2], [0.0, 0.0, 1.0]])
    return look_at(centre, target), k


def test_depth_is_camera_z_of_the_plane_through_the_pixel_centre() -> None:
    plane = meshes.transform_part(meshes.box(2000.0, 2000.0, 1.0), np.eye(3), np.array([0.0, 0.0, -1.0]))
    renderer = SceneRenderer(_geometry(plane), _lighting())
    extrinsic, k = _camera(np.array([30.0, -400.0, 500.0]), np.array([0.0, 0.0, 0.0]), 60.0, 24, 32)
    hits = renderer.cast(extrinsic, k, 24, 32)
    assert hits.valid.all()
    # Brute force: intersect each pixel-centre ray with z = 0 and take the camera z of the hit.
    rot, t = extrinsic[:3, :3], extrinsic[:3, 3]
    centre = -rot.T @ t
    v, u = np.mgrid[0:24, 0:32]
    rays = np.stack([u.ravel(), v.ravel(), np.ones(u.size)], 1) @ np.linalg.inv(k).T @ rot
    s = -centre[2] / rays[:, 2]
    world = centre + rays * s[:, None]
    z = (world @ rot.T + t)[:, 2]
    np.testing.assert_allclose(hits.depth.ravel(), z, rtol=2e-5)
    np.testing.assert_allclose(hits.points, world, atol=2e-2)


def test_interpolated_normals_follow_the_barycentric_convention() -> None:
    ball = meshes.sphere(100.0, 16)  # coarse: flat-face normals differ from radial ones by several degrees
    renderer = SceneRenderer(_geometry(ball), _lighting())
    extrinsic, k = _camera(np.array([0.0, -500.0, 80.0]), np.zeros(3), 120.0, 40, 40)
    hits = renderer.cast(extrinsic, k, 40, 40)
    radial = hits.points / np.linalg.norm(hits.points, axis=1, keepdims=True)
    cos = np.einsum("ij,ij->i", hits.normals, radial)
    assert hits.valid.sum() > 200
    assert np.percentile(cos, 1) > 0.998  # smooth shading normal ≈ the sphere's radial direction


def test_normals_face_the_camera_even_inside_a_shell() -> None:
    cup = meshes.open_cup(50.0, 60.0)
    renderer = SceneRenderer(_geometry(cup), _lighting())
    extrinsic, k = _camera(np.array([0.0, 0.0, 400.0]), np.array([0.0, 1.0, 0.0]), 200.0, 32, 32)
    hits = renderer.cast(extrinsic, k, 32, 32)
    assert np.all(np.einsum("ij,ij->i", hits.normals, hits.to_camera) > -0.05)


def test_lambert_shading_of_a_constant_albedo_plane() -> None:
    plane = meshes.transform_part(meshes.box(2000.0, 2000.0, 1.0), np.eye(3), np.array([0.0, 0.0, -1.0]))
    renderer = SceneRenderer(_geometry(plane), _lighting())
    extrinsic, k = _camera(np.array([0.0, -300.0, 500.0]), np.zeros(3), 40.0, 16, 16)
    image = renderer.render(extrinsic, k, 16, 16, noise=None).images[0]
    exposure = renderer.settings.exposure
    expected = (exposure * 0.5**2.2 * (0.2 + 0.8)) ** (1 / 2.2) * 255  # n·l = 1
    assert np.abs(image.astype(float) - expected).max() <= 1.0


def test_textured_albedo_varies_and_is_mip_filtered_far_away() -> None:
    plane = meshes.transform_part(meshes.box(4000.0, 4000.0, 1.0), np.eye(3), np.array([0.0, 0.0, -1.0]))
    geometry = _geometry(plane, texture=0)
    rng = np.random.default_rng(0)
    points = np.c_[rng.uniform(-500, 500, (4000, 2)), np.zeros(4000)].astype(np.float32)
    normals = np.tile(np.float32([0, 0, 1]), (4000, 1))
    material = np.zeros(4000, np.int32)
    near = sample_albedo(geometry, points, normals, material, np.full(4000, 0.5, np.float32))
    far = sample_albedo(geometry, points, normals, material, np.full(4000, 8.0, np.float32))
    assert near.std() > 0.05
    assert far.std() < near.std()  # a coarser mip level: less contrast per sample
    np.testing.assert_allclose(near.mean(), far.mean(), atol=0.03)
