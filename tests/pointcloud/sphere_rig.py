"""A sphere seen by a ring of cameras, with exact depth maps; and run folders built from it (tests and benches).

World units are millimetres. The sphere has centre ``SPHERE_CENTER`` and radius ``SPHERE_RADIUS``; camera i looks at
the centre from distance ``distance`` at azimuth 2πi/V (with a small elevation), so every view sees the sphere
fill most of its image. Pixels whose ray misses the sphere have depth 0.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ramvsnet.inference.run_folder import RunInfo, StageVolumes, write_volumes
from ramvsnet.io.cam_file import CamFile, write_cam_file
from ramvsnet.io.images import write_image
from ramvsnet.io.pair_file import write_pair_file
from ramvsnet.io.pfm import write_pfm

SPHERE_CENTER = np.array([0.0, 0.0, 0.0])
SPHERE_RADIUS = 100.0


@dataclass(frozen=True)
class SphereRig:
    """V cameras around the sphere: intrinsics (V, 3, 3), extrinsics (V, 4, 4), depths (V, H, W) float32."""

    intrinsics: np.ndarray
    extrinsics: np.ndarray
    depths: np.ndarray

    @property
    def size(self) -> tuple[int, int]:
        return self.depths.shape[1], self.depths.shape[2]


def look_at(eye: np.ndarray, target: np.ndarray, up: tuple[float, float, float] = (0.0, 0.0, 1.0)) -> np.ndarray:
    """(4, 4) world→camera of a camera at ``eye`` looking at ``target`` (x right, y down, z forward)."""
    z = target - eye
    z = z / np.linalg.norm(z)
    x = np.cross(z, np.asarray(up))
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    rot = np.stack([x, y, z])
    out = np.eye(4)
    out[:3, :3] = rot
    out[:3, 3] = -rot @ eye
    return out


def pixel_rays(intrinsic: np.ndarray, extrinsic: np.ndarray, height: int, width: int
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Camera centre (3,), world ray directions with camera z = 1 (H, W, 3), and camera rays (H, W, 3)."""
    v, u = np.meshgrid(np.arange(height, dtype=np.float64), np.arange(width, dtype=np.float64), indexing="ij")
    cam_rays = np.stack([u, v, np.ones_like(u)], axis=-1) @ np.linalg.inv(intrinsic).T
    rot = extrinsic[:3, :3]
    center = -rot.T @ extrinsic[:3, 3]
    return center, cam_rays @ rot, cam_rays


def sphere_depth(intrinsic: np.ndarray, extrinsic: np.ndarray, height: int, width: int) -> np.ndarray:
    """(H, W) float32 camera-z depth of the first ray-sphere intersection, 0 where the ray misses."""
    center, rays, _ = pixel_rays(intrinsic, extrinsic, height, width)
    oc = center - SPHERE_CENTER
    a = (rays * rays).sum(-1)
    b = 2 * (rays @ oc)
    c = oc @ oc - SPHERE_RADIUS**2
    disc = b * b - 4 * a * c
    t = (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a)
    return np.where(disc > 0, t, 0.0).astype(np.float32)


def make_rig(num_views: int = 6, height: int = 48, width: int = 64, distance: float = 400.0,
             arc: float = np.pi / 2) -> SphereRig:
    """Cameras at azimuths spread over ``arc`` radians around the sphere, elevation 0.3 rad."""
    focal = 1.2 * width
    k = np.array([[focal, 0, (width - 1) / 2], [0, focal, (height - 1) / 2], [0, 0, 1.0]])
    ks, es, ds = [], [], []
    for i in range(num_views):
        az = arc * i / max(num_views - 1, 1)
        eye = distance * np.array([np.cos(az) * np.cos(0.3), np.sin(az) * np.cos(0.3), np.sin(0.3)])
        e = look_at(eye, SPHERE_CENTER)
        ks.append(k)
        es.append(e)
        ds.append(sphere_depth(k, e, height, width))
    return SphereRig(np.stack(ks), np.stack(es), np.stack(ds))


def sphere_volumes(rig: SphereRig, view: int, planes: int = 8, spacing: float = 2.0, sdf_scale: float = 10.0
                   ) -> StageVolumes:
    """Last-stage volumes of one view with the analytic sphere distance: planes centred on the GT depth (or on the
    sphere centre's depth where the ray misses), S = tanh(signed distance / (sdf_scale · spacing))."""
    k, e = rig.intrinsics[view], rig.extrinsics[view]
    h, w = rig.size
    center_cam = e[:3, :3] @ SPHERE_CENTER + e[:3, 3]
    mid = np.where(rig.depths[view] > 0, rig.depths[view], center_cam[2]).astype(np.float64)
    offsets = (np.arange(planes) - (planes - 1) / 2) * spacing
    hypo = mid[None] + offsets[:, None, None]  # (D, H, W)
    cam_center, rays, _ = pixel_rays(k, e, h, w)
    pts = cam_center + hypo[..., None] * rays[None]  # (D, H, W, 3)
    dist = SPHERE_RADIUS - np.linalg.norm(pts - SPHERE_CENTER, axis=-1)  # > 0 inside
    signed = -dist  # positive outside = in front of the surface for these cameras
    sdf = np.tanh(signed / (sdf_scale * spacing))
    prob = np.exp(-((hypo - mid[None]) / spacing) ** 2)
    prob /= prob.sum(0, keepdims=True)
    return StageVolumes(prob=prob.astype(np.float32), sdf=sdf.astype(np.float32), hypotheses=hypo.astype(np.float32))


def write_run(root: Path, rig: SphereRig, depths: np.ndarray | None = None, confidences: np.ndarray | None = None,
              volumes: bool = False, num_sources: int | None = None, scene: str = "") -> Path:
    """Write a run folder (run.json, depth/, confidence/, cams/, images/, pair.txt[, volumes/]) from ``rig``."""
    root = Path(root)
    v = rig.depths.shape[0]
    h, w = rig.size
    depths = rig.depths if depths is None else depths
    confidences = np.ones_like(depths) if confidences is None else confidences
    pairs = {}
    for i in range(v):
        others = sorted((j for j in range(v) if j != i), key=lambda j: (abs(j - i), j))
        pairs[i] = [(j, 10.0 / abs(j - i)) for j in others[:num_sources]]
        write_pfm(root / "depth" / f"{i:08d}.pfm", depths[i].astype(np.float32))
        write_pfm(root / "confidence" / f"{i:08d}.pfm", confidences[i].astype(np.float32))
        write_cam_file(root / "cams" / f"{i:08d}_cam.txt", CamFile(rig.extrinsics[i], rig.intrinsics[i], 200.0, 2.0,
                                                                   192, 600.0))
        shade = np.clip(rig.depths[i] / 4, 0, 255).astype(np.uint8)
        write_image(root / "images" / f"{i:08d}.png", np.stack([shade, 255 - shade, np.full_like(shade, i)], -1))
        if volumes:
            write_volumes(root / "volumes" / f"{i:08d}.npz", [sphere_volumes(rig, i)], dtype=np.float32)
    write_pair_file(root / "pair.txt", pairs)
    info = RunInfo(model="ramvsnet", weights="none", weights_sha256="", model_config={}, theta=0.1, num_views=v,
                   scene=scene, input_size=(h, w), size=(h, w), view_ids=list(range(v)), save_volumes=volumes)
    (root / "run.json").write_text(info.to_json())
    return root


def write_sphere_scene(root: Path, rig: SphereRig) -> Path:
    """A scene folder with GT depths and gt/points.ply, gt/mesh.ply of the sphere (for evaluation tests)."""
    import trimesh

    root = Path(root)
    h, w = rig.size
    for i in range(rig.depths.shape[0]):
        write_image(root / "images" / f"{i:08d}.png", np.zeros((h, w, 3), np.uint8))
        write_cam_file(root / "cams" / f"{i:08d}_cam.txt", CamFile(rig.extrinsics[i], rig.intrinsics[i], 200.0, 2.0,
                                                                   192, 600.0))
        write_pfm(root / "depths" / f"{i:08d}.pfm", rig.depths[i])
    v = rig.depths.shape[0]
    write_pair_file(root / "pair.txt", {i: [(j, 1.0) for j in range(v) if j != i] for i in range(v)})
    mesh = trimesh.creation.icosphere(subdivisions=5, radius=SPHERE_RADIUS)
    (root / "gt").mkdir(parents=True, exist_ok=True)
    mesh.export(root / "gt" / "mesh.ply")
    trimesh.PointCloud(mesh.vertices).export(root / "gt" / "points.ply")
    (root / "scene.json").write_text(json.dumps({"units": "mm"}))
    return root
