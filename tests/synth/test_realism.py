"""The realism switches of ``ramvsnet synth``: each changes the images (rigs: the cameras) but never the GT of the
same cameras, is deterministic, and stays within the ranges docs/SYNTH.md documents."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest

from ramvsnet.cli import synth_command
from ramvsnet.errors import InputError
from ramvsnet.io.cam_file import read_cam_file
from ramvsnet.io.images import read_image
from ramvsnet.io.pair_file import read_pair_file
from ramvsnet.io.pfm import read_pfm
from ramvsnet.synth import meshes, photometric
from ramvsnet.synth.config import SynthConfig
from ramvsnet.synth.layout import Lighting, MaterialTable, SceneGeometry
from ramvsnet.synth.photometric import CameraParams, develop, draw_camera_params, vignetting
from ramvsnet.synth.render import RenderSettings, SceneRenderer
from ramvsnet.synth.rig import STEREO_DISPARITY_RANGE_AT_512, dtu_varied_rig, look_at
from ramvsnet.synth.scene_writer import write_scene

SMALL = {"views": 3, "height": 64, "width": 80, "lightings": 1, "seed": 4, "points_per_mm2": 0.05}


def _tree(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def scenes(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("realism")
    variants = {"plain": {}, "photometric": {"photometric": True}, "shadows": {"shadows": True},
                "dtu-varied": {"rig": "dtu-varied"}, "stereo": {"rig": "stereo"}, "orbit": {"rig": "orbit"}}
    return {name: write_scene(root / name, SynthConfig(**SMALL, **extra)) for name, extra in variants.items()}


def _images(scene: Path) -> list[np.ndarray]:
    return [read_image(scene / "images" / f"{v:08d}.png") for v in range(SMALL["views"])]


@pytest.mark.parametrize("switch", ["photometric", "shadows"])
def test_switch_changes_images_but_not_gt(scenes: dict[str, Path], switch: str) -> None:
    plain, other = _tree(scenes["plain"]), _tree(scenes[switch])
    assert plain.keys() == other.keys()
    for name in plain:
        if name.startswith(("depths/", "cams/", "regions/", "gt/")) or name == "pair.txt":
            assert plain[name] == other[name], name
    assert all(plain[f"images/{v:08d}.png"] != other[f"images/{v:08d}.png"] for v in range(SMALL["views"]))
    info = json.loads(other["scene.json"])
    assert info["realism"][switch] is True
    assert "realism" not in json.loads(plain["scene.json"])  # default scenes keep their bytes


@pytest.mark.parametrize("extra", [{"photometric": True, "shadows": True, "rig": "orbit"}, {"rig": "stereo"}])
def test_switches_are_deterministic(tmp_path: Path, extra: dict) -> None:
    config = SynthConfig(**{**SMALL, "views": 2, "height": 32, "width": 40}, **extra)
    a, b = _tree(write_scene(tmp_path / "a", config)), _tree(write_scene(tmp_path / "b", config))
    assert a == b


def test_photometric_parameters_are_in_their_ranges(scenes: dict[str, Path]) -> None:
    info = json.loads((scenes["photometric"] / "scene.json").read_text())
    views = info["realism"]["photometric_views"]
    assert len(views) == SMALL["views"]
    draws = [draw_camera_params(np.random.default_rng(s), 512) for s in range(300)]
    for p in [CameraParams(**{**v, "gains": tuple(v["gains"])}) for v in views] + draws:
        assert photometric.EXPOSURE_RANGE[0] - 1e-6 <= p.exposure <= photometric.EXPOSURE_RANGE[1] + 1e-6
        assert all(photometric.GAIN_RANGE[0] - 1e-6 <= g <= photometric.GAIN_RANGE[1] + 1e-6 for g in p.gains)
        assert photometric.JPEG_QUALITY_RANGE[0] <= p.jpeg_quality <= photometric.JPEG_QUALITY_RANGE[1]
        assert 0.0 <= p.vignetting <= 1.0 and 0.0 <= p.read_noise <= photometric.READ_NOISE_RANGE[1]
    blur = np.array([d.blur_sigma_px for d in draws])
    assert blur.max() <= 0.8 and blur.max() > 0.7
    assert draw_camera_params(np.random.default_rng(0), 1024).blur_sigma_px == pytest.approx(
        2 * draw_camera_params(np.random.default_rng(0), 512).blur_sigma_px)
    exposure = np.array([d.exposure for d in draws])
    assert exposure.min() < 0.8 and exposure.max() > 1.2 and abs(np.median(np.log(exposure))) < 0.05


def test_photometric_view_brightness_follows_exposure(scenes: dict[str, Path]) -> None:
    # Each photometric view's mean intensity over the plain one lies in the band the camera ranges allow.
    info = json.loads((scenes["photometric"] / "scene.json").read_text())
    for v, (plain, photo) in enumerate(zip(_images(scenes["plain"]), _images(scenes["photometric"]))):
        p = info["realism"]["photometric_views"][v]
        ratio = photo.astype(float).mean() / plain.astype(float).mean()
        low = (p["exposure"] * min(p["gains"]) * (1 - 0.44 * p["vignetting"])) ** (1 / 2.2) * 0.93
        high = (p["exposure"] * max(p["gains"])) ** (1 / 2.2) * 1.07
        assert low <= ratio <= high, (v, ratio, low, high)


def _flat(**kwargs: object) -> CameraParams:
    base = {"exposure": 1.0, "gains": (1.0, 1.0, 1.0), "full_well": 1000.0, "read_noise": 0.001, "vignetting": 0.0,
            "blur_sigma_px": 0.0, "jpeg_quality": 95}
    return CameraParams(**{**base, **kwargs})  # type: ignore[arg-type]


K = np.array([[80.0, 0.0, 39.5], [0.0, 80.0, 31.5], [0.0, 0.0, 1.0]])


def test_exposure_ratio_of_two_views_on_a_flat_field() -> None:
    field = np.full((64, 80, 3), 0.2, np.float32)
    dark, bright = develop(field, _flat(exposure=0.7), K, None), develop(field, _flat(exposure=1.3), K, None)
    ratio = bright.astype(float).mean() / dark.astype(float).mean()
    assert ratio == pytest.approx((1.3 / 0.7) ** (1 / 2.2), rel=0.02)
    tinted = develop(field, _flat(gains=(1.08, 1.0, 0.92)), K, None).astype(float).mean(axis=(0, 1))
    assert tinted[0] / tinted[1] == pytest.approx(1.08 ** (1 / 2.2), rel=0.02)
    assert tinted[2] / tinted[1] == pytest.approx(0.92 ** (1 / 2.2), rel=0.02)


def test_sensor_noise_grows_with_the_signal() -> None:
    rng = np.random.default_rng(0)
    noise = rng.standard_normal((64, 80, 3)).astype(np.float32)
    stds = []
    for level in (0.05, 0.6):
        image = develop(np.full((64, 80, 3), level, np.float32), _flat(), K, noise)
        linear = (image.astype(np.float64) / 255.0) ** 2.2
        stds.append(linear.std())
    expected = [np.sqrt(s / 1000.0 + 0.001**2) for s in (0.05, 0.6)]
    assert stds[1] > 2.0 * stds[0]
    np.testing.assert_allclose(stds, expected, rtol=0.35)  # JPEG and quantisation bend it a little


def test_vignetting_is_a_cos4_falloff() -> None:
    np.testing.assert_array_equal(vignetting(K, 64, 80, 0.0), 1.0)
    full = vignetting(K, 64, 80, 1.0)
    corner = 1.0 / (1.0 + (39.5**2 + 31.5**2) / 80.0**2) ** 2
    assert full.max() == pytest.approx(1.0, abs=1e-3) and full[0, 0] == pytest.approx(corner, rel=1e-5)
    half = vignetting(K, 64, 80, 0.5)
    assert half[0, 0] == pytest.approx(1.0 - 0.5 * (1.0 - corner), rel=1e-5)


def test_defocus_blurs_edges() -> None:
    edge = np.zeros((64, 80, 3), np.float32)
    edge[:, 40:] = 0.8
    sharp = develop(edge, _flat(), K, None).astype(float)
    soft = develop(edge, _flat(blur_sigma_px=0.8), K, None).astype(float)
    assert np.abs(np.diff(soft[32, :, 1])).max() < 0.8 * np.abs(np.diff(sharp[32, :, 1])).max()


def _box_over_plane() -> SceneGeometry:
    plane = meshes.transform_part(meshes.box(1000.0, 1000.0, 1.0), np.eye(3), np.array([0.0, 0.0, -1.0]))
    box = meshes.transform_part(meshes.box(100.0, 100.0, 20.0), np.eye(3), np.array([0.0, 0.0, 60.0]))
    verts = np.concatenate([plane.vertices, box.vertices])
    tris = np.concatenate([plane.triangles, box.triangles + len(plane.vertices)]).astype(np.int32)
    materials = MaterialTable(
        names=("thing",), texture=np.array([-1], np.int32), tint=np.full((1, 3), 0.5, np.float32),
        texel_mm=np.ones(1, np.float32), frame=np.eye(3, dtype=np.float32)[None],
        offset=np.zeros((1, 3), np.float32), specular=np.zeros(1, np.float32), shininess=np.full(1, 10, np.float32))
    normals = np.concatenate([meshes.crease_normals(plane.vertices, plane.triangles),
                              meshes.crease_normals(box.vertices, box.triangles)])
    return SceneGeometry(verts, tris, np.zeros(len(tris), np.int32), normals, materials, ("thing",))


def test_cast_shadow_under_a_floating_box() -> None:
    lighting = Lighting(np.array([0.2], np.float32), np.array([[[0.0, 0.0, 1.0]]], np.float32),
                        np.array([[0.8]], np.float32))
    geometry = _box_over_plane()
    extrinsic = look_at(np.array([0.0, -500.0, 600.0]), np.zeros(3))
    k = np.array([[60.0, 0.0, 31.5], [0.0, 60.0, 31.5], [0.0, 0.0, 1.0]])
    plain = SceneRenderer(geometry, lighting).render(extrinsic, k, 64, 64, None)
    shaded = SceneRenderer(geometry, lighting, RenderSettings(shadows=True)).render(extrinsic, k, 64, 64, None)
    np.testing.assert_array_equal(plain.hits.depth, shaded.hits.depth)
    ground = plain.hits.points[:, 2] < 1.0  # plane pixels (the points of valid pixels, row-major)
    under = ground & (np.abs(plain.hits.points[:, 0]) < 40) & (np.abs(plain.hits.points[:, 1]) < 40)
    far = ground & (np.hypot(plain.hits.points[:, 0], plain.hits.points[:, 1]) > 200)
    valid = plain.hits.valid.reshape(-1)
    a = plain.images[0].reshape(-1, 3)[valid].astype(float).mean(axis=1)
    b = shaded.images[0].reshape(-1, 3)[valid].astype(float).mean(axis=1)
    assert under.sum() > 10 and far.sum() > 10
    ambient_only = (0.9 * 0.5**2.2 * 0.2) ** (1 / 2.2) * 255
    assert np.all(b[under] <= ambient_only + 1.0) and np.all(a[under] > 1.5 * ambient_only)
    np.testing.assert_allclose(b[far], a[far], atol=1.0)  # open ground: unshadowed, unoccluded


def test_shadows_widen_the_specular_materials(scenes: dict[str, Path]) -> None:
    mats = json.loads((scenes["shadows"] / "scene.json").read_text())["realism"]["materials_specular"]
    ks = np.array([m["specular"] for m in mats])
    shin = np.array([m["shininess"] for m in mats])
    assert np.all((ks >= 0.02) & (ks <= 0.6)) and np.all((shin >= 5.0) & (shin <= 400.0))


@pytest.mark.parametrize("rig", ["dtu-varied", "stereo", "orbit"])
def test_rigs_give_valid_depth_ranges_and_pairs(scenes: dict[str, Path], rig: str) -> None:
    scene = scenes[rig]
    plain_cam = read_cam_file(scenes["plain"] / "cams" / "00000000_cam.txt")
    cam0 = read_cam_file(scene / "cams" / "00000000_cam.txt")
    assert not np.allclose(cam0.extrinsic, plain_cam.extrinsic)
    for v in range(SMALL["views"]):
        depth = read_pfm(scene / "depths" / f"{v:08d}.pfm")
        cam = read_cam_file(scene / "cams" / f"{v:08d}_cam.txt")
        valid = depth[depth > 0]
        assert valid.size > 0.2 * depth.size
        assert 250.0 < valid.min() and valid.max() < 1600.0
        assert cam.depth_min <= valid.min() and valid.max() <= cam.depth_end
    pairs = read_pair_file(scene / "pair.txt")
    assert list(pairs) == list(range(SMALL["views"]))
    assert all(len(s) == SMALL["views"] - 1 and s[0][1] > 0 for s in pairs.values())


def test_stereo_rig_is_a_parallel_line_with_the_documented_disparity_range(scenes: dict[str, Path]) -> None:
    cams = [read_cam_file(scenes["stereo"] / "cams" / f"{v:08d}_cam.txt") for v in range(SMALL["views"])]
    rot0 = cams[0].extrinsic[:3, :3]
    for cam in cams[1:]:
        angle = np.degrees(np.arccos(np.clip((np.trace(cam.extrinsic[:3, :3] @ rot0.T) - 1) / 2, -1, 1)))
        assert angle < 0.3
        offset = rot0 @ (cam.camera_center - cams[0].camera_center)  # in view 0's camera frame
        assert abs(offset[1]) < 0.5 and abs(offset[2]) < 0.5 and abs(offset[0]) > 10.0
    baseline = np.linalg.norm(cams[1].camera_center - cams[0].camera_center)
    depth = read_pfm(scenes["stereo"] / "depths" / "00000000.pfm")
    valid = depth[depth > 0].astype(np.float64)
    disparity = cams[0].intrinsic[0, 0] * baseline * (1.0 / valid.min() - 1.0 / valid.max())
    low, high = STEREO_DISPARITY_RANGE_AT_512
    scale = SMALL["width"] / 512.0
    assert low * scale - 0.1 <= disparity <= high * scale + 0.1


def test_dtu_varied_neighbours_are_5_to_10_cm_apart() -> None:
    for seed in range(4):
        for views in (8, 49):
            rig = dtu_varied_rig(views, 32, 40, np.random.default_rng(seed))
            c = rig.centres
            gaps = np.linalg.norm(c[:, None] - c[None], axis=-1) + np.eye(views) * 1e9
            assert 40.0 <= np.median(gaps.min(axis=1)) <= 115.0, (seed, views)
            distance = np.linalg.norm(c - np.array([0.0, 0.0, 40.0]), axis=1)
            assert np.all((distance > 500.0) & (distance < 800.0))


def test_cli_switches_and_bad_rig() -> None:
    parser = argparse.ArgumentParser()
    synth_command.register(parser.add_subparsers())
    config = synth_command.config_from_args(parser.parse_args(["synth", "out", "--realistic", "--rig", "orbit"]))
    assert config.photometric and config.shadows and config.rig == "orbit"
    config = synth_command.config_from_args(parser.parse_args(["synth", "out"]))
    assert config.realism_defaults
    with pytest.raises(InputError) as error:
        SynthConfig(rig="fisheye").validate()
    assert error.value.source == "--rig"
    with pytest.raises(InputError, match="stereo"):
        SynthConfig(rig="stereo").validate()  # 49 views: too long a line


def test_clutter_adds_a_room_but_keeps_gt_points_on_the_table(scenes: dict[str, Path], tmp_path: Path) -> None:
    from ramvsnet.pointcloud.ply import read_points
    from ramvsnet.synth.layout import GROUND_RADIUS_MM, TABLE_EDGE_MM

    cluttered = write_scene(tmp_path / "clutter", SynthConfig(**SMALL, clutter=True))
    plain = scenes["plain"]
    info = json.loads((cluttered / "scene.json").read_text())
    assert info["realism"]["clutter"] is True
    assert any(m["name"].startswith("clutter:") for m in info["materials"])
    far_plain = max(read_cam_file(plain / "cams" / f"{v:08d}_cam.txt").depth_max for v in range(SMALL["views"]))
    far = max(read_cam_file(cluttered / "cams" / f"{v:08d}_cam.txt").depth_max for v in range(SMALL["views"]))
    assert far > 1.5 * far_plain  # the floor and the room lie far beyond the table
    depth_plain = read_pfm(plain / "depths" / "00000000.pfm")
    depth = read_pfm(cluttered / "depths" / "00000000.pfm")
    assert (depth > 0).mean() >= (depth_plain > 0).mean()  # background where the plain scene shows nothing
    points = read_points(cluttered / "gt" / "points.ply")
    assert np.all(np.linalg.norm(points[:, :2], axis=1) <= GROUND_RADIUS_MM + 1.0)
    assert np.all(points[:, 2] >= -TABLE_EDGE_MM[1] - 1.0)
    a = _tree(cluttered)
    b = _tree(write_scene(tmp_path / "again", SynthConfig(**SMALL, clutter=True)))
    assert a == b
