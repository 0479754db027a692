"""``ramvsnet view`` on a DTU-sized run: 49 views of 1152×864 with volumes (issue 13, item 5).

The run (built once, then cached; see below) has the exact on-disk layout ``ramvsnet infer --save-volumes`` writes
(docs/FOLDERS.md), through the same writers (``write_pfm``, ``write_cam_file``, ``write_image``,
``write_volumes``, ``RunInfo``): 49 reference views of H×W = 864×1152, the paper's cascade of 64, 32 and 8 planes
at 1/4, 1/2 and 1 of the size (216×288, 432×576, 864×1152), float16 probability and distance volumes and float32
hypotheses, about 160 MB per view, 7.8 GB in all. Its scene folder (GT depth and region masks) is built alongside,
so the viewer has GT, errors and regions as for a ``synth`` scene. The arrays are synthetic, not network output: the
scene is a textured plane at 800 mm with a textureless sphere of radius 120 mm in front of it, seen by a 7×7 grid of
cameras 40 mm apart at z = 0, each turned to the sphere. Stage 1 spans 425–935 mm uniformly; stages 2 and 3 are
centred per pixel on the previous stage's expectation (spacings 5 and 2.5 mm). Each stage's probabilities are a
softmax of a Gaussian (σ one spacing) around the surface plus per-pixel noise (half a spacing), per-voxel logit
noise, and 5 % of pixels with a wrong peak; distances are tanh((surface − hypothesis) / (10 spacings)) plus noise;
``depth/`` is the θ-fusion (θ = 0.1, last stage) of the stored float16 volumes, ``confidence/`` CasMVSNet's
photometric confidence, ``kept_mass/`` the kept mass. The folder is cached under ``$RAMVSNET_BENCH_CACHE`` (or
``--cache DIR``; default ``<tmp>/ramvsnet-bench-large-view``) and reused while :data:`CACHE_VERSION` matches.

What is measured, on a fresh ``ramvsnet view RUN --host 127.0.0.1 --port P`` subprocess (the console script of
this interpreter's environment) by one :class:`workbench.viewer.wire.WireClient` (viser's websocket protocol, as a
browser speaks it, from this process), in this order, all times from ``time.perf_counter`` in this process:

* ``view_open_s_49x1152x864``: from starting the subprocess to the first client's scene being ready. The client
  connects as soon as the port accepts; ready is the later of (a) the client having received and decoded the
  ``/cloud/current`` and a non-empty ``/cloud/others`` point cloud and the point-count line ("… pass fusion …")
  and (b) the command printing its "serving … at URL" line (the app's constructor, with every panel's first
  contents, is done). ``view_serving_s_49x1152x864`` is (b) alone.
* ``view_open_rss_mb_49x1152x864``: VmHWM (peak resident set) of the process tree at that moment, MiB (the
  process and its descendants from ``/proc``, summed; the command has no children, so it is the process's own).
* ``view_sweep_s_49x1152x864``: from ready to the first view's θ-diagnostics line ("lowest AbsRel"): the sweep's
  worker thread, awaited here so that it does not share the CPU with the timed changes below.
* ``view_points_ms_2m_points``: the "max points" slider set to :data:`POINTS` + 10,000 from the client: ms to
  the decoded ``/cloud/others`` message, the last of that update. ``view_points_shown_2m_points``: the points then
  shown, counted in the decoded messages of both clouds (the rest is not measured unless it is ≥ :data:`POINTS`).
* ``view_theta_ms_2m_points``: with those points shown, the median over :data:`REPEATS` θ changes (after one
  warm-up) of the ms from the client's θ slider message to the decoded ``/cloud/current`` message (the re-fused
  view, as ``bench.theta_latency`` times it); ``view_theta_done_ms_2m_points``: to the last message of the same
  update (the distance-slice plot, after the point count, the statistics and the pixel curves), i.e. until the
  server is free for the next input.
* ``view_click_ms_2m_points``: the median over :data:`REPEATS` clicks (after one warm-up) on the current view's
  image plane (a ``ScenePointerMessage`` whose ray hits a different pixel each time) of the ms to the decoded
  update of the pixel-curves plot.
* ``view_rss_mb_2m_points``: VmHWM of the process tree after the θ changes and clicks.
* ``view_switch_s_49x1152x864``: the "view" dropdown set to the middle and then the last view: the median s to
  the decoded new ``/cloud/current`` (its volumes read from disk); each change is awaited to its end (the slice
  plot) and the client drains, then the first view is chosen again.
* ``view_peak_rss_mb_49x1152x864``: VmHWM of the process tree after all of the above (three views' volumes
  read, two θ sweeps more on the worker).

Between steps the client drains the server's messages until a quiet gap. A key that cannot be measured is None
(``bench/run.py`` leaves it out) with the reason on stderr, never zero. ``python -m bench.large_view`` prints the
JSON (``--views``, ``--size H W`` and ``--points`` give a smaller trial, whose keys name its size); ``run()``
returns the dict (``bench/run.py`` merges it). The machine's load matters: the figures are wall times of a
process that shares the CPU with whatever else runs.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bench.viewer_session import (
    ViewerProcess,
    connect,
    free_port,
    is_cloud,
    markdown_text,
    point_count,
    tree_peak_rss_mb,
    wait_for_message,
)

H, W = 864, 1152
VIEWS = 49
PLANES = (64, 32, 8)
SPACINGS = (None, 5.0, 2.5)  # stage 1 spans the depth range uniformly
DEPTH_MIN, DEPTH_MAX = 425.0, 935.0
THETA = 0.1
SOURCES = 10
POINTS = 2_000_000
REPEATS = 5
CACHE_VERSION = "1"
KEY = f"{VIEWS}x{W}x{H}"
_PLANE_Z, _SPHERE, _RADIUS = 800.0, np.array([0.0, 0.0, 680.0]), 120.0


# ------------------------------------------------------------------------------------------------ the run folder


def _log(message: str) -> None:
    print(f"large_view: {message}", file=sys.stderr, flush=True)


def cache_root(cache: str | Path | None = None) -> Path:
    """Where the run is cached: ``cache``, else ``$RAMVSNET_BENCH_CACHE``, else ``<tmp>/ramvsnet-bench-large-view``."""
    if cache is not None:
        return Path(cache)
    if os.environ.get("RAMVSNET_BENCH_CACHE"):
        return Path(os.environ["RAMVSNET_BENCH_CACHE"])
    return Path(tempfile.gettempdir()) / "ramvsnet-bench-large-view"


def _intrinsic(height: int, width: int) -> np.ndarray:
    focal = 1.0 * width  # DTU's rectified cameras: f ≈ 2890 px at 1600×1200, i.e. about W
    return np.array([[focal, 0.0, (width - 1) / 2], [0.0, focal, (height - 1) / 2], [0.0, 0.0, 1.0]])


def _extrinsic(index: int, grid: int) -> np.ndarray:
    """World→camera of camera ``index`` of a grid × grid rig at z = 0, 40 mm apart, turned to the sphere (world −y
    is image up)."""
    from ramvsnet.synth.rig import look_at

    row, col = divmod(index, grid)
    centre = np.array([(col - (grid - 1) / 2) * 40.0, (row - (grid - 1) / 2) * 40.0, 0.0])
    return look_at(centre, _SPHERE, up=np.array([0.0, -1.0, 0.0]))


def _render(intrinsic: np.ndarray, extrinsic: np.ndarray, size: tuple[int, int]
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(depth, RGB uint8, sphere mask) of the plane-and-sphere scene, exact per pixel."""
    height, width = size
    rotation, centre = extrinsic[:3, :3], -extrinsic[:3, :3].T @ extrinsic[:3, 3]
    v, u = np.meshgrid(np.arange(height, dtype=np.float64), np.arange(width, dtype=np.float64), indexing="ij")
    rays = np.stack([u, v, np.ones_like(u)], -1) @ np.linalg.inv(intrinsic).T @ rotation  # world, camera z = 1
    t_plane = (_PLANE_Z - centre[2]) / rays[..., 2]
    offset = centre - _SPHERE
    a = (rays ** 2).sum(-1)
    b = 2.0 * rays @ offset
    c = offset @ offset - _RADIUS ** 2
    disc = b * b - 4 * a * c
    t_sphere = np.where(disc >= 0, (-b - np.sqrt(np.maximum(disc, 0.0))) / (2 * a), np.inf)
    sphere = t_sphere < t_plane
    depth = np.where(sphere, t_sphere, t_plane)
    points = centre + depth[..., None] * rays
    shade = np.clip(0.35 + 0.65 * ((points - _SPHERE) / _RADIUS) @ np.array([0.3, -0.5, -0.81]), 0.0, 1.0)
    rng = np.random.default_rng(7)
    texture = np.full(depth.shape + (3,), 0.5)
    for channel in range(3):
        for _ in range(5):
            angle, period, phase = rng.uniform(0, np.pi), rng.uniform(4.0, 20.0), rng.uniform(0, 2 * np.pi)
            texture[..., channel] += 0.09 * np.sin(2 * np.pi / period * (np.cos(angle) * points[..., 0]
                                                                          + np.sin(angle) * points[..., 1]) + phase)
    albedo = np.where(sphere[..., None], np.array([0.75, 0.55, 0.35]) * shade[..., None], texture)
    rgb = np.clip(np.round(albedo * 255), 0, 255).astype(np.uint8)
    return depth.astype(np.float32), rgb, sphere


def _boundary(depth: np.ndarray) -> np.ndarray:
    """Pixels within 2 px of a jump of more than 2 % between 4-neighbours (docs/FOLDERS.md, "Regions")."""
    import cv2

    jump = np.zeros(depth.shape, dtype=bool)
    dx = np.abs(np.diff(depth, axis=1)) > 0.02 * np.minimum(depth[:, 1:], depth[:, :-1])
    dy = np.abs(np.diff(depth, axis=0)) > 0.02 * np.minimum(depth[1:], depth[:-1])
    jump[:, 1:] |= dx
    jump[:, :-1] |= dx
    jump[1:] |= dy
    jump[:-1] |= dy
    return cv2.dilate(jump.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0


def _softmax(logits: np.ndarray) -> np.ndarray:
    logits -= logits.max(0, keepdims=True)
    np.exp(logits, out=logits)
    logits /= logits.sum(0, keepdims=True)
    return logits


def _volumes(gt: np.ndarray, rng: np.random.Generator):
    """Per-stage (prob, sdf, hypotheses) float32 (D, H_s, W_s), stage s centred on stage s−1's expectation."""
    from ramvsnet.inference.run_folder import StageVolumes, stage_sizes

    stages = []
    grids = stage_sizes(gt.shape, len(PLANES))
    centre = None
    for index, (planes, (h, w)) in enumerate(zip(PLANES, grids)):
        stride = 2 ** (len(PLANES) - 1 - index)
        surface = gt[::stride, ::stride][:h, :w].astype(np.float32)
        if index == 0:
            spacing = (DEPTH_MAX - DEPTH_MIN) / (planes - 1)
            hyp = np.broadcast_to(np.linspace(DEPTH_MIN, DEPTH_MAX, planes, dtype=np.float32)[:, None, None],
                                  (planes, h, w))
        else:
            spacing = SPACINGS[index]
            up = np.repeat(np.repeat(centre, 2, 0), 2, 1)[:h, :w]
            hyp = up[None] + ((np.arange(planes, dtype=np.float32) - (planes - 1) / 2) * spacing)[:, None, None]
        estimate = surface + rng.normal(scale=0.5 * spacing, size=(h, w)).astype(np.float32)
        wrong = rng.random((h, w)) < 0.05  # a wrong peak: somewhere else in the stage's range
        estimate = np.where(wrong, hyp[0] + rng.random((h, w), dtype=np.float32) * (hyp[-1] - hyp[0]), estimate)
        logits = -0.5 * ((hyp - estimate[None]) / spacing) ** 2
        logits += rng.standard_normal(logits.shape, dtype=np.float32) * np.float32(0.3)
        prob = _softmax(logits)
        sdf = np.tanh((surface[None] - hyp) / (10.0 * spacing))
        sdf += rng.standard_normal(sdf.shape, dtype=np.float32) * np.float32(0.05)
        np.clip(sdf, -0.999, 0.999, out=sdf)
        centre = (prob * hyp).sum(0)
        stages.append(StageVolumes(prob=prob.astype(np.float32), sdf=sdf.astype(np.float32),
                                   hypotheses=np.ascontiguousarray(hyp, dtype=np.float32)))
    return stages


def build_run(cache: str | Path | None = None, views: int = VIEWS, size: tuple[int, int] = (H, W)) -> Path:
    """The cached run folder of the benchmark (built when absent or of another :data:`CACHE_VERSION`)."""
    import torch

    from ramvsnet import __version__
    from ramvsnet.inference.run_folder import RUN_JSON, RunFolder, RunInfo, write_volumes
    from ramvsnet.io.atomic import atomic_path
    from ramvsnet.io.cam_file import CamFile, write_cam_file
    from ramvsnet.io.images import write_image, write_mask
    from ramvsnet.io.pair_file import write_pair_file
    from ramvsnet.io.pfm import write_pfm
    from ramvsnet.models.confidence import photometric_confidence
    from ramvsnet.models.config import ModelConfig
    from ramvsnet.pointcloud.refusion import refuse_depth_and_mass

    root = cache_root(cache) / f"v{CACHE_VERSION}_{views}x{size[1]}x{size[0]}"
    run_dir, scene_dir = root / "run", root / "scene"
    if (root / "complete").is_file():
        return run_dir
    if root.exists():
        shutil.rmtree(root)
    _log(f"building the {views}-view {size[1]}×{size[0]} run with volumes in {root} (once)")
    start = time.perf_counter()
    config = ModelConfig.ramvsnet(num_hypotheses=PLANES, theta=THETA, fusion_stages="last")
    grid = math.ceil(math.sqrt(views))
    intrinsic = _intrinsic(*size)
    extrinsics = [_extrinsic(i, grid) for i in range(views)]
    centres = np.stack([-e[:3, :3].T @ e[:3, 3] for e in extrinsics])
    pairs = {}
    for i in range(views):
        distance = np.linalg.norm(centres - centres[i], axis=1)
        others = [int(j) for j in np.argsort(distance, kind="stable") if j != i][:SOURCES]
        pairs[i] = [(j, float(1000.0 / (1.0 + distance[j]))) for j in others]
    cam = (DEPTH_MIN, (DEPTH_MAX - DEPTH_MIN) / 191, 192, DEPTH_MAX)
    run, rng = RunFolder(run_dir), np.random.default_rng(0)
    for i in range(views):
        depth, rgb, sphere = _render(intrinsic, extrinsics[i], size)
        boundary = _boundary(depth)
        write_image(scene_dir / "images" / f"{i:08d}.png", rgb)
        write_cam_file(scene_dir / "cams" / f"{i:08d}_cam.txt", CamFile(extrinsics[i], intrinsic, *cam))
        write_pfm(scene_dir / "depths" / f"{i:08d}.pfm", depth)
        write_mask(scene_dir / "regions" / f"{i:08d}_boundary.png", boundary)
        write_mask(scene_dir / "regions" / f"{i:08d}_textureless.png", sphere & ~boundary)
        stages = _volumes(depth, rng)
        stored = [dataclasses.replace(s, prob=s.prob.astype(np.float16).astype(np.float32),
                                      sdf=s.sdf.astype(np.float16).astype(np.float32)) for s in stages]
        last = stored[-1]
        fused, kept = refuse_depth_and_mass(torch.from_numpy(last.prob), torch.from_numpy(last.sdf),
                                            torch.from_numpy(last.hypotheses), THETA, config.fusion_fallback,
                                            config.fusion_min_kept_mass)
        confidence = photometric_confidence(torch.from_numpy(last.prob)[None])[0]
        write_pfm(run.depth_path(i), fused.numpy().astype(np.float32))
        write_pfm(run.confidence_path(i), confidence.numpy().astype(np.float32))
        write_pfm(run.kept_mass_path(i), kept.numpy().astype(np.float32))
        write_cam_file(run.cam_path(i), CamFile(extrinsics[i], intrinsic, *cam))
        write_image(run.image_path(i), rgb)
        write_volumes(run.volumes_path(i), stages)
        del stages, stored
    write_pair_file(scene_dir / "pair.txt", pairs)
    write_pair_file(run.pair_path, pairs)
    (scene_dir / "scene.json").write_text(json.dumps({"generator": "bench.large_view", "units": "mm",
                                                      "licence": "CC0"}) + "\n")
    info = RunInfo(model="ramvsnet", weights="(synthetic volumes of bench/large_view.py)", weights_sha256="",
                   model_config=dataclasses.asdict(config), theta=THETA, num_views=5,
                   scene=str(scene_dir.resolve()), input_size=size, size=size, view_ids=list(range(views)),
                   timings_s={}, package_version=__version__, torch_version=torch.__version__, device="cpu",
                   precision="bf16", save_volumes=True)
    with atomic_path(run_dir / RUN_JSON) as tmp:
        tmp.write_text(info.to_json())
    (root / "complete").write_text(CACHE_VERSION + "\n")
    _log(f"built in {time.perf_counter() - start:.0f} s")
    return run_dir


# ------------------------------------------------------------------------------------------------ the measurement


def _uuid_by_label(client, message_type: str, label: str) -> str:
    found = [m for m in client.messages if m.type == message_type and m.fields["props"].get("label") == label]
    if not found:
        raise RuntimeError(f"no {message_type} labelled {label!r}")
    return found[-1].fields["uuid"]


def _plot_in_folder(client, folder: str) -> str:
    """The uuid of the plotly element inside the GUI folder labelled ``folder``."""
    container = _uuid_by_label(client, "GuiFolderMessage", folder)
    plots = [m for m in client.messages if m.type == "GuiPlotlyMessage" and m.fields.get("container_uuid") == container]
    if not plots:
        raise RuntimeError(f"no plot in the folder {folder!r}")
    return plots[-1].fields["uuid"]


def _frustum_scale(run_dir: Path) -> float:
    """:attr:`workbench.viewer.state.RunViewer.frustum_scale` of the run, from its depth maps."""
    from ramvsnet.inference.run_folder import RunFolder
    from workbench.viewer.state import FRUSTUM_SCALE_OF_DEPTH

    run = RunFolder.open(run_dir)
    medians = []
    for view in run.info().view_ids:
        depth = run.read_depth(view)
        medians.append(float(np.median(depth[depth > 0])) if (depth > 0).any() else 1.0)
    return FRUSTUM_SCALE_OF_DEPTH * float(np.median(medians))


def _click_ray(run_dir: Path, view_id: int, scale: float, u: float, v: float
               ) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """A viewer ray (origin, direction) through pixel (u, v) of the image the workbench draws in the view's frustum
    (the geometry of :meth:`workbench.viewer.state.RunViewer.frustum`, from the run's files)."""
    from ramvsnet.inference.run_folder import RunFolder
    from workbench.viewer.picking import frustum_fov_aspect, frustum_plane_depth

    run = RunFolder.open(run_dir)
    cam = run.read_cam(view_id)
    k, e = np.asarray(cam.intrinsic), np.asarray(cam.extrinsic)
    size = run.read_depth(view_id).shape
    fov, aspect = frustum_fov_aspect(k, size)
    plane_depth = frustum_plane_depth(fov, aspect, scale)
    rotation, position = e[:3, :3].T, -e[:3, :3].T @ e[:3, 3]
    target = position + rotation @ (plane_depth * np.linalg.inv(k) @ np.array([u, v, 1.0]))
    origin = position - 3.0 * plane_depth * rotation[:, 2]
    return tuple(float(x) for x in origin), tuple(float(x) for x in target - origin)


def measure(run_dir: Path, key: str = KEY, points: int = POINTS, open_timeout: float = 600.0,
            timeout: float = 180.0) -> dict[str, float | None]:
    """The figures of the module docstring for the run folder ``run_dir`` with at least ``points`` points shown
    (the point budget is set 10,000 above it; None: not measured, the reason on stderr)."""
    from ramvsnet.inference.run_folder import RunFolder

    shown_key = "2m_points" if points == 2_000_000 else f"{points}_points"
    names = [f"view_open_s_{key}", f"view_serving_s_{key}", f"view_open_rss_mb_{key}", f"view_sweep_s_{key}",
             f"view_points_ms_{shown_key}", f"view_points_shown_{shown_key}", f"view_theta_ms_{shown_key}",
             f"view_theta_done_ms_{shown_key}", f"view_click_ms_{shown_key}", f"view_rss_mb_{shown_key}",
             f"view_switch_s_{key}", f"view_peak_rss_mb_{key}"]
    out: dict[str, float | None] = dict.fromkeys(names)
    budget = points + 10_000
    view_ids = RunFolder.open(run_dir).info().view_ids
    height, width = RunFolder.open(run_dir).read_depth(view_ids[0]).shape
    port = free_port()
    viewer = ViewerProcess(run_dir, port)
    client = None
    step = "opening"
    try:
        client = connect(viewer, f"ws://127.0.0.1:{port}", open_timeout)
        seen: dict[str, float] = {}

        def scene_ready(message) -> bool:
            if is_cloud("/cloud/current")(message):
                seen["current"] = message.received
            elif is_cloud("/cloud/others")(message) and point_count(message) > 0:
                seen["others"] = message.received
            elif "pass fusion" in markdown_text(message):
                seen["count"] = message.received
            return len(seen) == 3

        remaining = open_timeout - (time.perf_counter() - viewer.start)
        wait_for_message(client, scene_ready, remaining, "initial scene (both point clouds and the point count)")
        while viewer.line_time("serving") is None:
            viewer.check_alive()
            client.receive(0.05)
        serving = viewer.line_time("serving")
        ready = max(max(seen.values()), serving)
        out[f"view_open_s_{key}"] = ready - viewer.start
        out[f"view_serving_s_{key}"] = serving - viewer.start
        out[f"view_open_rss_mb_{key}"] = tree_peak_rss_mb(viewer.process.pid)
        _log(f"open: {ready - viewer.start:.1f} s, VmHWM {out[f'view_open_rss_mb_{key}']:.0f} MiB")

        step = "the θ sweep of the first view"
        swept = client.wait_for(lambda m: "lowest AbsRel" in markdown_text(m), timeout)
        if swept is not None:
            out[f"view_sweep_s_{key}"] = swept.received - ready
        else:
            _log(f"{step} did not finish within {timeout:.0f} s; measuring without waiting for it")
        client.receive(0.5)

        step = "raising the point budget"
        budget_slider = _uuid_by_label(client, "GuiSliderMessage", "max points (downsampling)")
        theta = _uuid_by_label(client, "GuiSliderMessage", "θ (|S| ≤ θ)")
        view_dropdown = _uuid_by_label(client, "GuiDropdownMessage", "view")
        curves = _plot_in_folder(client, "Pixel (click the highlighted image)")
        slices = _plot_in_folder(client, "Distance slices")
        sent = time.perf_counter()
        client.send("GuiUpdateMessage", uuid=budget_slider, updates={"value": budget})
        current = wait_for_message(client, is_cloud("/cloud/current"), timeout,
                                   "/cloud/current after the budget change")
        others = wait_for_message(client, is_cloud("/cloud/others"), timeout,
                                  "/cloud/others after the budget change")
        shown = point_count(current) + point_count(others)
        if shown < points:
            raise RuntimeError(f"only {shown:,} points shown at a budget of {budget:,}")
        out[f"view_points_ms_{shown_key}"] = 1e3 * (others.received - sent)
        out[f"view_points_shown_{shown_key}"] = shown
        client.receive(0.5)  # /cloud/others is the update's last message

        step = "θ changes"
        to_points, to_done = [], []
        for repeat, value in enumerate([0.5] + [round(float(x), 2) for x in np.linspace(0.05, 0.95, REPEATS)]):
            sent = time.perf_counter()
            client.send("GuiUpdateMessage", uuid=theta, updates={"value": value})
            cloud = wait_for_message(client, is_cloud("/cloud/current"), timeout, f"/cloud/current at θ = {value}")
            done = wait_for_message(client, lambda m: m.type == "GuiUpdateMessage" and m.fields["uuid"] == slices,
                                    timeout, f"the slice plot at θ = {value}")
            if repeat:
                to_points.append(1e3 * (cloud.received - sent))
                to_done.append(1e3 * (done.received - sent))
            client.receive(0.3)
        out[f"view_theta_ms_{shown_key}"] = statistics.median(to_points)
        out[f"view_theta_done_ms_{shown_key}"] = statistics.median(to_done)

        step = "clicks"
        clicks, scale = [], _frustum_scale(run_dir)
        for repeat in range(REPEATS + 1):
            u, v = (0.2 + 0.6 * repeat / REPEATS) * (width - 1), (0.7 - 0.4 * repeat / REPEATS) * (height - 1)
            origin, direction = _click_ray(run_dir, view_ids[0], scale, u, v)
            sent = time.perf_counter()
            client.send("ScenePointerMessage", event_type="click", ray_origin=origin, ray_direction=direction,
                        screen_pos=((0.5, 0.5),), modifier=None)
            wait_for_message(client, lambda m: m.type == "GuiUpdateMessage" and m.fields["uuid"] == curves, timeout,
                  f"the curves of pixel ({u:.0f}, {v:.0f})")
            if repeat:
                clicks.append(1e3 * (time.perf_counter() - sent))
            client.receive(0.3)
        out[f"view_click_ms_{shown_key}"] = statistics.median(clicks)
        out[f"view_rss_mb_{shown_key}"] = tree_peak_rss_mb(viewer.process.pid)

        step = "view changes"
        switches = []
        for view in (view_ids[len(view_ids) // 2], view_ids[-1], view_ids[0]):
            sent = time.perf_counter()
            client.send("GuiUpdateMessage", uuid=view_dropdown, updates={"value": str(view)})
            cloud = wait_for_message(client, is_cloud("/cloud/current"), timeout, f"/cloud/current of view {view}")
            wait_for_message(client, lambda m: m.type == "GuiUpdateMessage" and m.fields["uuid"] == slices, timeout,
                  f"the end of the change to view {view}")
            if view != view_ids[0]:
                switches.append(cloud.received - sent)
            client.receive(0.5)
        out[f"view_switch_s_{key}"] = statistics.median(switches)
        out[f"view_peak_rss_mb_{key}"] = tree_peak_rss_mb(viewer.process.pid)
    except Exception as error:  # what was measured stays; the rest is absent, with the reason
        _log(f"stopped at {step}: {error}")
        if out[f"view_peak_rss_mb_{key}"] is None and viewer.process.poll() is None:
            out[f"view_peak_rss_mb_{key}"] = tree_peak_rss_mb(viewer.process.pid)
    finally:
        if client is not None:
            client.close()
        viewer.stop()
    for name, value in out.items():
        if value is None:
            _log(f"{name} not measured")
    return out


def run(cache: str | Path | None = None, views: int = VIEWS, size: tuple[int, int] = (H, W),
        points: int = POINTS) -> dict[str, float | None]:
    run_dir = build_run(cache, views, size)
    return measure(run_dir, f"{views}x{size[1]}x{size[0]}", points)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cache", type=Path, help="where the run is built and kept (default: $RAMVSNET_BENCH_CACHE "
                                                   "or <tmp>/ramvsnet-bench-large-view)")
    parser.add_argument("--views", type=int, default=VIEWS, help="views of the run (a smaller trial; the keys name it)")
    parser.add_argument("--size", type=int, nargs=2, default=(H, W), metavar=("H", "W"), help="size of the run")
    parser.add_argument("--points", type=int, default=POINTS, help="points to show (default 2,000,000)")
    args = parser.parse_args(argv)
    print(json.dumps(run(args.cache, args.views, tuple(args.size), args.points)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
