"""Whole synthetic scenes: GT consistency across views, masks, determinism, readers, bad input."""

from __future__ import annotations

import os
import shutil
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest

from ramvsnet.data.dataset import DatasetConfig, MVSDataset
from ramvsnet.data.scene_folder import load_scene_folder
from ramvsnet.errors import InputError
from ramvsnet.io.cam_file import read_cam_file
from ramvsnet.io.images import read_image, read_mask
from ramvsnet.io.pair_file import read_pair_file
from ramvsnet.io.pfm import read_pfm
from ramvsnet.synth import scene_writer
from ramvsnet.synth.config import SynthConfig
from ramvsnet.synth.scene_writer import generate_scenes, generate_scenes_once, write_scene

CONFIG = SynthConfig(views=4, height=96, width=128, lightings=2, seed=5)


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_scene(tmp_path_factory.mktemp("synth") / "scene", CONFIG)


def _views(scene: Path) -> list[tuple[np.ndarray, object]]:
    return [(read_pfm(scene / "depths" / f"{v:08d}.pfm"), read_cam_file(scene / "cams" / f"{v:08d}_cam.txt"))
            for v in range(CONFIG.views)]


def _raycaster(scene: Path):  # noqa: ANN202
    import open3d as o3d

    mesh = o3d.io.read_triangle_mesh(str(scene / "gt" / "mesh.ply"))
    caster = o3d.t.geometry.RaycastingScene()
    caster.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
    return caster


def test_gt_depth_reprojects_consistently_between_views(scene: Path) -> None:
    import open3d as o3d

    caster = _raycaster(scene)
    views = _views(scene)
    h, w = CONFIG.height, CONFIG.width
    for i, (depth_i, cam_i) in enumerate(views):
        rows, cols = np.nonzero(depth_i > 0)
        z = depth_i[rows, cols].astype(np.float64)
        k_i, e_i = cam_i.intrinsic, cam_i.extrinsic
        cam_pts = np.linalg.inv(k_i) @ np.stack([cols, rows, np.ones_like(cols)]) * z
        world = (e_i[:3, :3].T @ (cam_pts - e_i[:3, 3:4])).T
        for j, (depth_j, cam_j) in enumerate(views):
            if i == j:
                continue
            p = cam_j.extrinsic[:3, :3] @ world.T + cam_j.extrinsic[:3, 3:4]
            uv = (cam_j.intrinsic @ p)[:2] / p[2]
            inside = (p[2] > 0) & (uv[0] >= 0) & (uv[0] <= w - 1) & (uv[1] >= 0) & (uv[1] <= h - 1)
            # Co-visible: nothing of the GT mesh lies between camera j and the point.
            centre = cam_j.camera_center
            rays = np.concatenate([np.broadcast_to(centre, world.shape), world - centre], axis=1)
            t_hit = caster.cast_rays(o3d.core.Tensor(rays.astype(np.float32)))["t_hit"].numpy()
            covisible = inside & (t_hit >= 0.995)
            # Bilinear inverse depth of view j (exact on planes) where its 4 pixels see one continuous surface.
            u0 = np.clip(np.floor(uv[0]).astype(int), 0, w - 2)
            v0 = np.clip(np.floor(uv[1]).astype(int), 0, h - 2)
            quad = np.stack([depth_j[v0, u0], depth_j[v0, u0 + 1], depth_j[v0 + 1, u0], depth_j[v0 + 1, u0 + 1]])
            smooth = (quad.min(0) > 0) & (quad.max(0) <= 1.02 * quad.min(0))
            fu, fv = uv[0] - u0, uv[1] - v0
            inv = 1.0 / np.where(quad > 0, quad, 1.0)
            inv_d = ((1 - fu) * (1 - fv) * inv[0] + fu * (1 - fv) * inv[1] + (1 - fu) * fv * inv[2]
                     + fu * fv * inv[3])
            check = covisible & smooth
            assert check.sum() > 0.2 * len(z), (i, j, check.sum())
            rel = np.abs(p[2] * inv_d - 1.0)[check]
            assert np.mean(rel <= 0.005) >= 0.99, (i, j, np.mean(rel <= 0.005))


def test_depth_line_covers_the_visible_geometry_at_dtu_like_depths(scene: Path) -> None:
    for depth, cam in _views(scene):
        valid = depth[depth > 0]
        assert cam.depth_num == CONFIG.depth_num
        assert cam.depth_min <= valid.min() and valid.max() <= cam.depth_end
        assert 380.0 < valid.min() and valid.max() < 1000.0
        np.testing.assert_allclose(cam.depth_min + cam.depth_interval * (cam.depth_num - 1), cam.depth_end)


def _gradient(image: np.ndarray) -> np.ndarray:
    gray = cv2.GaussianBlur(cv2.cvtColor(image, cv2.COLOR_RGB2GRAY).astype(np.float32), (0, 0), 1.0)
    gx = cv2.Sobel(gray, cv2.CV_32F, 1, 0, ksize=3) / 8.0
    gy = cv2.Sobel(gray, cv2.CV_32F, 0, 1, ksize=3) / 8.0
    return np.hypot(gx, gy)


def test_textureless_mask_marks_flat_image_regions(scene: Path) -> None:
    flat, textured, views_with_mask = [], [], 0
    for v in range(CONFIG.views):
        image = read_image(scene / "images" / f"{v:08d}.png")
        mask = read_mask(scene / "regions" / f"{v:08d}_textureless.png")
        boundary = read_mask(scene / "regions" / f"{v:08d}_boundary.png")
        depth = read_pfm(scene / "depths" / f"{v:08d}.pfm")
        grad = _gradient(image)
        views_with_mask += bool(mask.any())
        inner = cv2.erode(mask.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0  # the blur reaches 1 px out
        flat.append(grad[inner])
        textured.append(grad[(depth > 0) & ~mask & ~boundary])
        assert not (mask & (depth <= 0)).any() and not (mask & boundary).any()
    flat_all, textured_all = np.concatenate(flat), np.concatenate(textured)
    assert views_with_mask >= CONFIG.views // 2 and flat_all.size > 0.01 * CONFIG.views * 96 * 128
    assert np.median(flat_all) < 1.5  # gray levels per pixel: sensor noise and smooth shading only
    assert np.median(flat_all) < 0.35 * np.median(textured_all)


def test_boundary_mask_marks_depth_discontinuities(scene: Path) -> None:
    for v in range(CONFIG.views):
        depth = read_pfm(scene / "depths" / f"{v:08d}.pfm").astype(np.float64)
        mask = read_mask(scene / "regions" / f"{v:08d}_boundary.png")
        assert mask.any()
        valid = depth > 0
        # Outside the mask every 4-neighbour pair has GT and differs by at most 2 %.
        for a, b, va, vb, ma, mb in (
            (depth[:, :-1], depth[:, 1:], valid[:, :-1], valid[:, 1:], mask[:, :-1], mask[:, 1:]),
            (depth[:-1], depth[1:], valid[:-1], valid[1:], mask[:-1], mask[1:]),
        ):
            outside = ~ma & ~mb
            jump = (va != vb) | (va & vb & (np.abs(a - b) > 0.02 * np.minimum(a, b)))
            assert not (outside & jump).any()
        # Inside the mask, a jump pair (or GT next to no GT) has a pixel within 2 px: both lie within 3 px.
        d = np.where(valid, depth, np.nan)
        pad = np.pad(d, 3, constant_values=np.nan)
        windows = np.lib.stride_tricks.sliding_window_view(pad, (7, 7))
        with warnings.catch_warnings():  # windows without GT give NaN (All-NaN slice): not an edge
            warnings.simplefilter("ignore", RuntimeWarning)
            hi, lo = np.nanmax(windows, axis=(2, 3)), np.nanmin(windows, axis=(2, 3))
        has_gap = np.isnan(windows).any(axis=(2, 3)) & ~np.isnan(windows).all(axis=(2, 3))
        edge = has_gap | (hi > 1.02 * lo)
        # Image borders pad with "no GT": exclude the 3-pixel frame from this direction of the check.
        core = np.zeros_like(mask)
        core[3:-3, 3:-3] = True
        assert edge[mask & core].all()


def test_other_files_are_complete_and_readable(scene: Path) -> None:
    pairs = read_pair_file(scene / "pair.txt")
    assert list(pairs) == list(range(CONFIG.views))
    assert all(len(s) == CONFIG.views - 1 for s in pairs.values())
    for k in range(CONFIG.lightings):
        assert len(list((scene / "lightings" / str(k)).glob("*.png"))) == CONFIG.views
    default = CONFIG.default_lighting
    assert (scene / "images" / "00000000.png").read_bytes() == \
        (scene / "lightings" / str(default) / "00000000.png").read_bytes()
    assert (read_image(scene / "lightings" / "0" / "00000000.png") !=
            read_image(scene / "lightings" / "1" / "00000000.png")).any()
    import json

    import open3d as o3d

    info = json.loads((scene / "scene.json").read_text())
    assert info["units"] == "mm" and info["seed"] == CONFIG.seed and info["textures"]
    assert all(t["licence"] for t in info["textures"])
    cloud = o3d.t.io.read_point_cloud(str(scene / "gt" / "points.ply"))
    assert len(cloud.point.positions) == info["gt"]["points_count"] > 1000
    assert "colors" in cloud.point and "normals" in cloud.point


def test_datasets_read_the_scene(scene: Path) -> None:
    folder = load_scene_folder(scene)
    assert folder.view_ids == list(range(CONFIG.views)) and folder.has_depths
    dataset = MVSDataset([folder], DatasetConfig(num_views=3, mode="train"))
    assert len(dataset) == CONFIG.views
    sample = dataset[0]
    assert tuple(sample.images.shape) == (3, 3, CONFIG.height, CONFIG.width)
    depth = read_pfm(scene / "depths" / "00000000.pfm")
    np.testing.assert_allclose(sample.depth_gt.numpy(), depth)


def _tree_bytes(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_same_seed_gives_the_same_bytes(tmp_path: Path) -> None:
    config = SynthConfig(views=3, height=32, width=48, lightings=2, seed=11, points_per_mm2=0.2)
    a = _tree_bytes(write_scene(tmp_path / "a", config))
    b = _tree_bytes(write_scene(tmp_path / "b", config))
    assert a.keys() == b.keys() and len(a) > 20
    assert all(a[name] == b[name] for name in a)
    c = _tree_bytes(write_scene(tmp_path / "c", SynthConfig(views=3, height=32, width=48, lightings=2, seed=12,
                                                               points_per_mm2=0.2)))
    assert a["images/00000000.png"] != c["images/00000000.png"]


TINY = SynthConfig(views=2, height=16, width=16, lightings=1, points_per_mm2=0.05)


def test_existing_scene_is_refused_unless_overwrite(tmp_path: Path) -> None:
    out = tmp_path / "out"
    generate_scenes(out, TINY, 2)
    assert sorted(p.name for p in out.iterdir()) == ["scene_0000", "scene_0001"]
    with pytest.raises(InputError, match="already holds"):
        generate_scenes(out, TINY, 1)
    before = (out / "scene_0000" / "images" / "00000000.png").stat().st_mtime_ns
    generate_scenes(out, TINY, 1, overwrite=True)
    assert (out / "scene_0000" / "images" / "00000000.png").stat().st_mtime_ns != before
    with pytest.raises(InputError, match="already holds"):
        write_scene(out / "scene_0000", TINY)
    with pytest.raises(InputError, match="itself a scene"):
        generate_scenes(out / "scene_0000", TINY, 1, overwrite=True)
    assert not [p for p in out.iterdir() if p.name.startswith(".")]


def test_generate_scenes_once_keeps_a_complete_set_and_renders_an_incomplete_one(tmp_path: Path) -> None:
    out = tmp_path / "cache"
    first = generate_scenes_once(out, TINY, 2)
    assert [p.name for p in first] == ["scene_0000", "scene_0001"]
    stamp = (out / "scene_0000" / "images" / "00000000.png").stat().st_mtime_ns
    assert generate_scenes_once(out, TINY, 2) == first  # complete: kept
    assert (out / "scene_0000" / "images" / "00000000.png").stat().st_mtime_ns == stamp
    shutil.rmtree(out / "scene_0001")  # one scene missing: the set is rendered again
    assert generate_scenes_once(out, TINY, 2) == first
    assert (out / "scene_0001" / "cams" / "00000000_cam.txt").is_file()
    assert (out / "scene_0000" / "images" / "00000000.png").stat().st_mtime_ns != stamp


@pytest.mark.parametrize("scenes", [0, -1, 2.0])
def test_impossible_scene_counts(tmp_path: Path, scenes: object) -> None:
    with pytest.raises(InputError) as error:
        generate_scenes(tmp_path / "out", TINY, scenes)  # type: ignore[arg-type]
    assert error.value.source == "--scenes"
    assert not (tmp_path / "out").exists()


def test_unwritable_out(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(InputError):
        generate_scenes(blocker / "out", TINY, 1)
    with pytest.raises(InputError, match="not a folder"):
        generate_scenes(blocker, TINY, 1)
    if os.geteuid() != 0:  # root ignores permissions
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o500)
        with pytest.raises(InputError):
            generate_scenes(locked, TINY, 1)


def test_nothing_half_written_on_failure(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    real = scene_writer.render_scene

    def failing(folder: Path, config: SynthConfig, index: int = 0, **kwargs: object) -> None:
        if index == 1:
            (folder / "images").mkdir(parents=True)
            raise RuntimeError("boom")
        real(folder, config, index, **kwargs)

    monkeypatch.setattr(scene_writer, "render_scene", failing)
    out = tmp_path / "out"
    with pytest.raises(RuntimeError):
        generate_scenes(out, TINY, 2)
    assert not out.exists()
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    with pytest.raises(RuntimeError):
        generate_scenes(out, TINY, 2)
    assert [p.name for p in out.iterdir()] == ["keep.txt"]


def test_overwrite_never_replaces_a_folder_that_only_has_images(tmp_path: Path,
                                                                  capsys: pytest.CaptureFixture[str]) -> None:
    """A COLMAP project (images/, sparse/, database.db) is not a scene: ``sample --overwrite`` refuses to replace
    it, as one line, and leaves it as it was."""
    from ramvsnet.cli import main

    project = tmp_path / "proj"
    (project / "images").mkdir(parents=True)
    (project / "sparse" / "0").mkdir(parents=True)
    (project / "images" / "a.jpg").write_bytes(b"jpeg")
    (project / "database.db").write_bytes(b"db")
    before = sorted(str(p.relative_to(project)) for p in project.rglob("*"))
    assert main(["sample", "demo", str(project), "--overwrite"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a scene folder" in err[0], err
    assert sorted(str(p.relative_to(project)) for p in project.rglob("*")) == before
