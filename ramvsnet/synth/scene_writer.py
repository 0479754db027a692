"""Render synthetic scenes with ground truth and write them as scene folders (docs/FOLDERS.md).

One scene folder::

    images/00000000.png                  RGB under the default lighting (index L // 2; DTU's light 3 of 7)
    lightings/<k>/00000000.png           the same view under lighting k = 0..L−1 (only when L > 1; k = L // 2
                                         repeats images/ so that a training loader can index all L uniformly)
    cams/00000000_cam.txt                extrinsic, intrinsic, "DEPTH_MIN DEPTH_INTERVAL DEPTH_NUM DEPTH_MAX":
                                         the view's visible GT depth range widened by 2 %, DEPTH_NUM planes (192)
    pair.txt                             MVSNet view-selection score, top 10 sources
    depths/00000000.pfm                  GT depth (camera z, mm), 0 where the ray hits nothing
    regions/00000000_textureless.png     constant-albedo surface away from edges (uint8 0/255)
    regions/00000000_boundary.png        within 2 px of a depth discontinuity (> 2 % relative jump)
    gt/mesh.ply                          the scene mesh (world, mm; the ground disc is one-sided)
    gt/points.ply                        area-uniform samples (1 per mm²) that some view sees (depth test),
                                         with outward normals and their albedo as colour
    scene.json                           generator, version, seed, settings, objects, materials, textures
                                         with origin and licence, units "mm"

Determinism: every random draw comes from ``numpy.random.SeedSequence(seed, spawn_key=(scene index, stream))``
(stream 0: layout, lights, the ``dtu`` rig, points; stream 1: the noise of view v under lighting k, spawn key
``(index, 1, v, k)``; stream 2: view v's camera model under ``--photometric``, ``(index, 2, v)``; stream 3: the
other rigs; stream 4: the specular materials of ``--shadows``; stream 5: the table, room and background objects
of ``--clutter``); no file holds a time or a path, so the same seed
and settings give the same bytes. With every switch off (docs/SYNTH.md) a scene is byte-identical to one written
before the switches existed; otherwise scene.json gains a ``realism`` entry recording them and the per-view
camera parameters.

Atomicity: :func:`write_scene` and :func:`generate_scenes` build everything in a temporary folder inside the
destination's parent and rename it into place at the end, so no half-written scene is ever visible.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
from collections.abc import Callable
from concurrent.futures import Future
from pathlib import Path

import numpy as np

from ramvsnet import __version__
from ramvsnet.errors import InputError
from ramvsnet.io.atomic import atomic_path
from ramvsnet.io.cam_file import CamFile, write_cam_file
from ramvsnet.io.images import write_image, write_mask
from ramvsnet.io.pair_file import write_pair_file
from ramvsnet.io.pfm import write_pfm
from ramvsnet.io.temp_names import owned_prefix, sweep_stale
from ramvsnet.io.writer_threads import started_thread_pool
from ramvsnet.synth.config import SynthConfig
from ramvsnet.synth.destination import STAGING_PREFIX, build_scene_folder, is_scene_folder
from ramvsnet.synth.layout import (
    SceneGeometry,
    add_clutter,
    build_lightings,
    build_scene,
    clutter_free_triangles,
    vary_specular,
)
from ramvsnet.synth.photometric import CameraParams, draw_camera_params
from ramvsnet.synth.regions import boundary_mask, shading_creases, textureless_mask
from ramvsnet.synth.render import RenderSettings, SceneRenderer, sample_albedo
from ramvsnet.synth.rig import build_rig, dtu_like_rig
from ramvsnet.synth.surface_points import sample_surface
from ramvsnet.synth.textures import TEXTURE_SOURCES
from ramvsnet.synth.view_selection import point_visibility, select_sources, view_selection_scores

__all__ = ["FORMAT_VERSION", "generate_scenes", "is_scene_folder", "render_scene", "scene_name", "write_scene"]

#: Version of the layout and generator behaviour recorded in scene.json.
FORMAT_VERSION = 1
#: Points used for the view-selection score.
_PAIR_POINTS = 4096
#: Relative margin added on both sides of each view's visible depth range.
_DEPTH_MARGIN = 0.02

Progress = Callable[[int], None]


def scene_name(index: int) -> str:
    """Folder name of scene ``index`` inside the ``synth`` output folder."""
    return f"scene_{index:04d}"


def _view_id(view: int) -> str:
    return f"{view:08d}"


def _write_ply_points(path: Path, points: np.ndarray, normals: np.ndarray, colors: np.ndarray) -> None:
    """Binary PLY: float32 x y z nx ny nz, uint8 red green blue (colours from [0, 1] albedo)."""
    import open3d as o3d

    cloud = o3d.t.geometry.PointCloud(o3d.core.Tensor(np.ascontiguousarray(points, dtype=np.float32)))
    cloud.point.normals = o3d.core.Tensor(np.ascontiguousarray(normals, dtype=np.float32))
    cloud.point.colors = o3d.core.Tensor(np.rint(np.clip(colors, 0.0, 1.0) * 255.0).astype(np.uint8))
    with atomic_path(path) as tmp:
        if not o3d.t.io.write_point_cloud(str(tmp), cloud, write_ascii=False, compressed=False):
            raise OSError(f"open3d could not write {path}")


def _write_ply_mesh(path: Path, geometry: SceneGeometry) -> None:
    import open3d as o3d

    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(geometry.vertices),
                                     o3d.utility.Vector3iVector(geometry.triangles.astype(np.int32)))
    with atomic_path(path) as tmp:
        if not o3d.io.write_triangle_mesh(str(tmp), mesh, write_ascii=False, compressed=False,
                                          write_vertex_normals=False, write_vertex_colors=False):
            raise OSError(f"open3d could not write {path}")


def _depth_line(depth: np.ndarray, depth_num: int, fallback: tuple[float, float]) -> tuple[float, float, float]:
    """(DEPTH_MIN, DEPTH_INTERVAL, DEPTH_MAX) covering a view's valid depths with a 2 % margin, 0.01 mm steps."""
    valid = depth[depth > 0]
    low, high = (float(valid.min()), float(valid.max())) if valid.size else fallback
    d_min = math.floor(low * (1.0 - _DEPTH_MARGIN) * 100.0) / 100.0
    d_max = math.ceil(high * (1.0 + _DEPTH_MARGIN) * 100.0) / 100.0
    return d_min, (d_max - d_min) / (depth_num - 1), d_max


def _scene_json(config: SynthConfig, index: int, geometry: SceneGeometry, points_kept: int,
                cameras: list[CameraParams | None]) -> str:
    import open3d as o3d
    import skimage

    table = geometry.materials
    used = sorted({int(t) for t in table.texture if t >= 0})
    info = {
        "generator": "ramvsnet.synth",
        "version": __version__,
        "format": FORMAT_VERSION,
        "seed": config.seed,
        "scene_index": index,
        "units": "mm",
        "settings": {
            "views": config.views, "height": config.height, "width": config.width,
            "lightings": config.lightings, "depth_num": config.depth_num, "sources": config.sources,
            "noise_sigma": config.noise_sigma, "points_per_mm2": config.points_per_mm2,
        },
        "lightings": {
            "count": config.lightings,
            "default": config.default_lighting,
            "images": "images/<id>.png is lighting <default>",
            "folder": "lightings/<k>/<id>.png for k in 0..count-1" if config.lightings > 1 else None,
        },
        "objects": list(geometry.objects),
        "materials": [
            {"name": name, "texture": TEXTURE_SOURCES[t].name if t >= 0 else None, "textureless": bool(t < 0)}
            for name, t in zip(table.names, table.texture.tolist())
        ],
        "textures": [
            {"name": TEXTURE_SOURCES[t].name, "kind": TEXTURE_SOURCES[t].kind, "origin": TEXTURE_SOURCES[t].origin,
             "licence": TEXTURE_SOURCES[t].licence} for t in used
        ],
        "gt": {
            "depths": "depths/<id>.pfm: camera z in mm, 0 = no surface",
            "mesh": "gt/mesh.ply",
            "points": "gt/points.ply",
            "points_count": points_kept,
        },
        "regions": {
            "boundary": "regions/<id>_boundary.png: within 2 px of a > 2 % relative depth jump",
            "textureless": "regions/<id>_textureless.png: constant-albedo surface, 2 px from any edge",
        },
        "pair": "MVSNet view-selection score (theta0 5 deg, sigma1 1, sigma2 10), top sources",
        "software": {"scikit-image": skimage.__version__, "open3d": o3d.__version__},
    }
    if not config.realism_defaults:  # recorded only when used, so that default scenes keep their bytes
        info["realism"] = {
            **config.switches,
            "docs": "docs/SYNTH.md",
            "photometric_views": [c.as_json() for c in cameras if c is not None] if config.photometric else None,
            "materials_specular": ([{"name": n, "specular": round(float(k), 6), "shininess": round(float(e), 4)}
                                    for n, k, e in zip(table.names, table.specular, table.shininess)]
                                   if config.shadows else None),
        }
    return json.dumps(info, indent=2) + "\n"


def render_scene(folder: str | Path, config: SynthConfig, index: int = 0, *,
                 progress: Progress | None = None) -> None:
    """Render scene ``index`` of ``config`` into ``folder`` (created; written in place, not atomically).

    Args:
        folder: the scene folder to fill (normally a temporary one, see :func:`write_scene`).
        config: the settings (validated by the caller).
        index: the scene's index; with ``config.seed`` it fixes every random draw.
        progress: called with 1 after each view.
    """
    folder = Path(folder)
    rng = np.random.default_rng(np.random.SeedSequence(config.seed, spawn_key=(index, 0)))
    geometry = build_scene(rng)
    lighting = build_lightings(rng, config.lightings)
    if config.clutter:
        geometry = add_clutter(geometry, _stream(config, index, 5))
    if config.shadows:
        geometry = vary_specular(geometry, _stream(config, index, 4))
    renderer = SceneRenderer(geometry, lighting, RenderSettings(noise_sigma=config.noise_sigma,
                                                                shadows=config.shadows))
    if config.rig == "dtu":  # the original rig draws from stream 0, as before the other rigs existed
        rig = dtu_like_rig(config.views, config.height, config.width, rng)
    else:
        rig = build_rig(config.rig, config.views, config.height, config.width, _stream(config, index, 3),
                        probe=lambda e, k, h, w: renderer.cast(e, k, h, w).depth)
    cameras = [draw_camera_params(_stream(config, index, 2, view), config.width) if config.photometric else None
               for view in range(config.views)]
    for sub in ("images", "cams", "depths", "regions", "gt"):
        (folder / sub).mkdir(parents=True, exist_ok=True)
    if config.lightings > 1:
        for k in range(config.lightings):
            (folder / "lightings" / str(k)).mkdir(parents=True, exist_ok=True)

    h, w = config.height, config.width
    depths = np.zeros((config.views, h, w), dtype=np.float32)
    textureless_ids = geometry.materials.textureless
    pending: list[Future] = []
    with started_thread_pool(2, "ramvsnet-synth-writer") as pool:  # see ramvsnet.io.writer_threads
        for view in range(config.views):  # a loop over views: each is one vectorised ray cast + shading
            noise = [np.random.default_rng(np.random.SeedSequence(config.seed, spawn_key=(index, 1, view, k)))
                     for k in range(config.lightings)]
            result = renderer.render(rig.extrinsics[view], rig.intrinsics[view], h, w, noise, camera=cameras[view])
            hits = result.hits
            depths[view] = hits.depth
            normal_map = np.zeros((h * w, 3), dtype=np.float32)
            normal_map[hits.valid.reshape(-1)] = hits.normals
            boundary = boundary_mask(hits.depth)
            creases = shading_creases(normal_map.reshape(h, w, 3), hits.valid)
            textureless = textureless_mask(hits.material, textureless_ids, boundary, creases)
            vid = _view_id(view)
            jobs = [
                (write_image, folder / "images" / f"{vid}.png", result.images[config.default_lighting]),
                (write_pfm, folder / "depths" / f"{vid}.pfm", hits.depth),
                (write_mask, folder / "regions" / f"{vid}_boundary.png", boundary),
                (write_mask, folder / "regions" / f"{vid}_textureless.png", textureless),
            ]
            if config.lightings > 1:
                jobs += [(write_image, folder / "lightings" / str(k) / f"{vid}.png", result.images[k])
                         for k in range(config.lightings)]
            pending += [pool.submit(fn, path, data) for fn, path, data in jobs]
            if len(pending) > 6 * len(jobs):  # bound the images waiting in memory
                for future in pending[: len(pending) - 3 * len(jobs)]:
                    future.result()
                pending = pending[len(pending) - 3 * len(jobs):]
            if progress is not None:
                progress(1)

        valid_all = depths[depths > 0]
        fallback = (float(valid_all.min()), float(valid_all.max())) if valid_all.size else (425.0, 935.0)
        for view in range(config.views):
            d_min, interval, d_max = _depth_line(depths[view], config.depth_num, fallback)
            extrinsic = rig.extrinsics[view] + 0.0  # no "-0.0" in the file
            cam = CamFile(extrinsic, rig.intrinsics[view], d_min, interval, config.depth_num, d_max)
            pending.append(pool.submit(write_cam_file, folder / "cams" / f"{_view_id(view)}_cam.txt", cam))

        # --clutter: GT points cover the table top and what stands on it (like DTU's evaluation mask), not the room
        table_only = clutter_free_triangles(geometry) if config.clutter else None
        samples = sample_surface(geometry, config.points_per_mm2, rng, table_only)
        seen = point_visibility(samples.points, depths, rig.extrinsics, rig.intrinsics)
        kept = samples.subset(seen.any(axis=0))
        seen = seen[:, seen.any(axis=0)]
        pick = np.sort(rng.choice(len(kept.points), size=min(_PAIR_POINTS, len(kept.points)), replace=False))
        scores = view_selection_scores(kept.points[pick], seen[:, pick], rig.centres)
        pending.append(pool.submit(write_pair_file, folder / "pair.txt", select_sources(scores, config.sources)))
        level0 = np.zeros(len(kept.points), dtype=np.float32)
        colors = sample_albedo(geometry, kept.points, kept.normals, kept.material, level0)
        pending.append(pool.submit(_write_ply_points, folder / "gt" / "points.ply", kept.points, kept.normals,
                                   colors))
        pending.append(pool.submit(_write_ply_mesh, folder / "gt" / "mesh.ply", geometry))
        for future in pending:
            future.result()
    (folder / "scene.json").write_text(_scene_json(config, index, geometry, len(kept.points), cameras),
                                       encoding="utf-8")


def _stream(config: SynthConfig, index: int, *key: int) -> np.random.Generator:
    """The generator of stream ``key`` of scene ``index`` (see the module docstring)."""
    return np.random.default_rng(np.random.SeedSequence(config.seed, spawn_key=(index, *key)))


def _writable_dir(path: Path) -> bool:
    """Create ``path`` (and parents) if needed; False if it cannot be created."""
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:
        return False
    return path.is_dir()


def _staging(parent: Path, source: Path) -> Path:
    """A new staging folder in ``parent``, after sweeping those of killed writers (see ramvsnet.io.temp_names)."""
    sweep_stale(parent, STAGING_PREFIX)
    try:
        return Path(tempfile.mkdtemp(prefix=owned_prefix(STAGING_PREFIX), dir=parent))
    except OSError as error:
        raise InputError(source, "", f"cannot write there ({error.strerror or error})") from None


def write_scene(out: str | Path, config: SynthConfig, index: int = 0, *, overwrite: bool = False,
                progress: Progress | None = None) -> Path:
    """Render one scene into the scene folder ``out``, atomically.

    Args:
        out: the scene folder to create. It must not exist, be empty, or (with ``overwrite``) be a scene folder.
        config: the settings.
        index: scene index (with ``config.seed``, fixes the scene).
        overwrite: replace an existing scene folder.
        progress: called with 1 per rendered view.

    Returns:
        ``out`` as a Path.

    Raises:
        InputError: impossible settings, ``out`` unwritable, or ``out`` holding a scene (without ``overwrite``)
            or other files.
    """
    config.validate()
    return build_scene_folder(out, lambda folder: render_scene(folder, config, index, progress=progress),
                              overwrite=overwrite)


def _move_into_place(built: Path, target: Path, staging: Path) -> None:
    """Rename ``built`` onto ``target``; an existing ``target`` is moved into ``staging`` (deleted with it)."""
    aside = staging / f"old-{target.name}"
    if target.exists():
        os.replace(target, aside)
    try:
        os.replace(built, target)
    except BaseException:
        if not target.exists() and aside.is_dir():
            os.replace(aside, target)  # the rename failed or was interrupted: the old scene stays
        raise


def generate_scenes(out: str | Path, config: SynthConfig, scenes: int, *, overwrite: bool = False,
                    progress: Progress | None = None) -> list[Path]:
    """Render ``scenes`` scenes into ``out/scene_0000``, ``out/scene_0001``, ...; all appear at the end.

    Args:
        out: the output folder (created if needed; other files in it are left alone).
        config: settings shared by all scenes; scene i uses ``(config.seed, i)``.
        scenes: how many scenes (1–100000).
        overwrite: allow ``out`` to hold scene folders already; those named like the new ones are replaced.
        progress: called with 1 per rendered view.

    Returns:
        The scene folders written.

    Raises:
        InputError: impossible settings, an unwritable ``out``, or ``out`` holding a scene without ``overwrite``.
    """
    config.validate()
    if isinstance(scenes, bool) or not isinstance(scenes, int) or not 1 <= scenes <= 100_000:
        raise InputError("--scenes", "", f"must be an integer between 1 and 100000, got {scenes!r}")
    out = Path(out)
    existed = out.exists()
    if existed:
        if not out.is_dir():
            raise InputError(out, "", "exists and is not a folder")
        if is_scene_folder(out):
            raise InputError(out, "", "is itself a scene folder; give a new folder (scenes go in subfolders)")
        held = sorted(child.name for child in out.iterdir() if is_scene_folder(child))
        if held and not overwrite:
            raise InputError(out, "", f"already holds {len(held)} scene(s) ({held[0]}, ...); use --overwrite "
                                      f"to replace them")
    if not _writable_dir(out):
        raise InputError(out, "", "cannot create the folder")
    if not os.access(out, os.W_OK):
        raise InputError(out, "", "the folder is not writable")
    staging = _staging(out, out)
    try:
        for index in range(scenes):
            render_scene(staging / scene_name(index), config, index, progress=progress)
        targets = []
        for index in range(scenes):
            target = out / scene_name(index)
            _move_into_place(staging / scene_name(index), target, staging)
            targets.append(target)
    except OSError as error:
        raise InputError(out, "", f"cannot write the scenes ({error.strerror or error})") from None
    finally:
        shutil.rmtree(staging, ignore_errors=True)
        if not existed and out.is_dir() and not any(out.iterdir()):
            out.rmdir()
    return targets


def generate_scenes_once(out: str | Path, config: SynthConfig, scenes: int) -> list[Path]:
    """``out/scene_0000`` … ``out/scene_{scenes-1}``: kept as they are when every one is a scene folder already (a
    previous call wrote them; ``generate_scenes`` writes all or none), otherwise rendered again over whatever is
    there. The benchmarks' cache of held-out scenes; the caller keys ``out`` by the settings."""
    targets = [Path(out) / scene_name(index) for index in range(scenes)]
    if all(is_scene_folder(target) for target in targets):
        return targets
    return generate_scenes(out, config, scenes, overwrite=True)
