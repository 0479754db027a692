"""CPU ray casting and shading of a synthetic scene (open3d ``RaycastingScene``, numpy).

For one view, all H·W rays are cast at once. Ray directions are ``Rᵀ K⁻¹ [u, v, 1]ᵀ`` (camera-frame z = 1), so
open3d's ``t_hit`` (in units of the direction's length) *is* the depth: the camera z of the hit, not the ray
length. Pixel (u, v) is sampled at its centre (integer coordinates, OpenCV convention): one ray per pixel, no
anti-aliasing, so the GT depth is exactly the depth of the surface seen through the pixel centre.

Shading (display = (exposure · radiance)^(1/2.2), with albedo decoded from the textures' sRGB by ^2.2)::

    radiance = albedo · (ambient + Σ_k I_k max(0, n·l_k)) + Σ_k I_k k_s max(0, n·h_k)^shininess   (n·l_k > 0)

with smooth shading normals n interpolated from the mesh's corner normals (barycentrics from open3d), turned
towards the camera (surfaces are two-sided), h_k the Blinn half vector. By default no cast shadows; with
``RenderSettings.shadows`` (``--shadows``) each light term is multiplied by its visibility (one occlusion ray per
pixel and light) and the ambient by an ambient-occlusion factor (a few short hemisphere rays). Albedo comes from
triplanar mapping (:mod:`ramvsnet.synth.textures`) with the mip level chosen per pixel from the pixel footprint
(depth / f). Sensor noise is zero-mean (triangular, near
Gaussian) in display units, drawn from a generator the caller seeds per view and lighting; the result is
rounded to uint8. With a per-view camera model (``--photometric``) the linear radiance is instead developed by
:func:`ramvsnet.synth.photometric.develop` (exposure, white balance, vignetting, defocus, shot and read noise,
JPEG). Rays that hit nothing see a dark constant background with noise and have no GT depth (0).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from ramvsnet.synth.affine import apply_linear
from ramvsnet.synth.layout import Lighting, SceneGeometry
from ramvsnet.synth.photometric import CameraParams, develop
from ramvsnet.synth.textures import MIP_LEVELS, load_textures

__all__ = ["RenderSettings", "SceneRenderer", "SurfaceHits", "ViewRender", "sample_albedo"]


@dataclass(frozen=True)
class RenderSettings:
    """Photometric settings.

    Attributes:
        noise_sigma: standard deviation of the sensor noise, in display units ([0, 1] = [0, 255]).
        exposure: multiplier of the linear radiance before the display curve.
        background: linear-free display RGB of rays that hit nothing.
        shadows: cast shadows and ambient occlusion (``--shadows``; see :meth:`SceneRenderer.light_visibility`
            and :meth:`SceneRenderer.ambient_occlusion`).
        shadow_offset_mm: shadow and occlusion rays start this far off the surface, along the shading normal.
        ao_rays: ambient-occlusion rays per pixel (a fixed cosine-weighted pattern in a tangent frame).
        ao_distance_mm: occluders farther than this do not darken the ambient term.
        ao_strength: ambient is scaled by ``1 − ao_strength · occluded fraction``.
    """

    noise_sigma: float = 0.01
    exposure: float = 0.9
    background: tuple[float, float, float] = (0.05, 0.05, 0.06)
    shadows: bool = False
    shadow_offset_mm: float = 0.5
    ao_rays: int = 8
    ao_distance_mm: float = 25.0
    ao_strength: float = 0.8


@dataclass(frozen=True, eq=False)
class SurfaceHits:
    """The surface seen through every pixel of one view.

    Attributes:
        depth: (H, W) float32 camera z of the hit, mm; 0 where the ray hits nothing.
        material: (H, W) int32 material id of the hit; −1 where the ray hits nothing.
        points: (N, 3) float32 world hit points of the N valid pixels (row-major order), mm.
        normals: (N, 3) float32 unit shading normals, turned towards the camera.
        to_camera: (N, 3) float32 unit vectors from the hit towards the camera centre.
        footprint: (N,) float32 size of the pixel on a fronto-parallel surface at that depth, mm.
    """

    depth: np.ndarray
    material: np.ndarray
    points: np.ndarray
    normals: np.ndarray
    to_camera: np.ndarray
    footprint: np.ndarray

    @property
    def valid(self) -> np.ndarray:
        """(H, W) bool, True where a surface was hit."""
        return self.material >= 0


@dataclass(frozen=True, eq=False)
class ViewRender:
    """One rendered view.

    Attributes:
        hits: the :class:`SurfaceHits` (GT depth and materials).
        images: (L, H, W, 3) uint8 RGB, one image per lighting condition.
    """

    hits: SurfaceHits
    images: np.ndarray


def _bilinear_mirrored(texture: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Sample (h, w, 3) ``texture`` at texel coordinates x (column), y (row) with mirrored repeat → (N, 3).

    Coordinates are first folded into one mirrored period [0, 2w) × [0, 2h); ``cv2.remap`` with
    ``BORDER_REFLECT`` then reads the second half of the period mirrored (fast, multithreaded bilinear).
    """
    h, w = texture.shape[:2]
    count = len(x)
    cols = 1024
    rows = max(1, -(-count // cols))
    map_x = np.zeros(rows * cols, dtype=np.float32)
    map_y = np.zeros(rows * cols, dtype=np.float32)
    map_x[:count] = np.mod(x, 2 * w)
    map_y[:count] = np.mod(y, 2 * h)
    out = cv2.remap(texture, map_x.reshape(rows, cols), map_y.reshape(rows, cols), cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_REFLECT)
    return out.reshape(-1, 3)[:count]


def sample_albedo(geometry: SceneGeometry, points: np.ndarray, normals: np.ndarray, material: np.ndarray,
                  footprint: np.ndarray) -> np.ndarray:
    """Albedo (display-encoded, in [0, 1]) of surface points.

    Args:
        geometry: the scene (its material table).
        points: (N, 3) world points, mm.
        normals: (N, 3) unit normals (sign irrelevant).
        material: (N,) material ids.
        footprint: (N,) sampling footprint, mm (picks the mip level: log2(footprint / texel size), rounded).

    Returns:
        (N, 3) float32.
    """
    table = geometry.materials
    textures = load_textures()
    out = np.empty((len(points), 3), dtype=np.float32)
    # A loop over the scene's materials (about 10–20), each vectorised over its pixels.
    for m in np.unique(material):
        sel = np.nonzero(material == m)[0]
        if table.texture[m] < 0:
            out[sel] = table.tint[m]
            continue
        frame = table.frame[m]
        p = apply_linear(frame, points[sel]) + table.offset[m]
        n = apply_linear(frame, normals[sel])
        n = n * n
        n = n * n
        weight = n / n.sum(axis=1, keepdims=True)
        level = np.clip(np.rint(np.log2(np.maximum(footprint[sel], 1e-6) / table.texel_mm[m])), 0,
                        MIP_LEVELS - 1).astype(np.int64)
        albedo = np.empty((len(sel), 3), dtype=np.float32)
        for lev in np.unique(level):
            at = np.nonzero(level == lev)[0]
            tex = textures[table.texture[m]].levels[lev]
            q = p[at] / (table.texel_mm[m] * 2.0 ** lev)
            albedo[at] = (weight[at, 0:1] * _bilinear_mirrored(tex, q[:, 1], q[:, 2])
                          + weight[at, 1:2] * _bilinear_mirrored(tex, q[:, 0], q[:, 2])
                          + weight[at, 2:3] * _bilinear_mirrored(tex, q[:, 0], q[:, 1]))
        out[sel] = albedo * table.tint[m]
    return out


class SceneRenderer:
    """Casts and shades views of one :class:`SceneGeometry` under its :class:`Lighting` conditions."""

    def __init__(self, geometry: SceneGeometry, lighting: Lighting, settings: RenderSettings | None = None) -> None:
        import open3d as o3d

        self.geometry = geometry
        self.lighting = lighting
        self.settings = settings or RenderSettings()
        self._o3d = o3d
        self._scene = o3d.t.geometry.RaycastingScene()
        self._scene.add_triangles(o3d.core.Tensor(geometry.vertices.astype(np.float32)),
                                  o3d.core.Tensor(geometry.triangles.astype(np.uint32)))
        self._ray_key: tuple | None = None
        self._rays = np.empty((0, 3), dtype=np.float32)

    def _camera_rays(self, intrinsic: np.ndarray, height: int, width: int) -> np.ndarray:
        """(H·W, 3) float32 ``K⁻¹ [u, v, 1]ᵀ`` (camera frame, z = 1), cached for the last K and size."""
        key = (height, width, intrinsic.tobytes())
        if self._ray_key != key:
            v, u = np.meshgrid(np.arange(height, dtype=np.float64), np.arange(width, dtype=np.float64),
                               indexing="ij")
            pix = np.stack([u.ravel(), v.ravel(), np.ones(height * width)], axis=1)
            self._rays = apply_linear(np.linalg.inv(intrinsic), pix).astype(np.float32)
            self._ray_key = key
        return self._rays

    def cast(self, extrinsic: np.ndarray, intrinsic: np.ndarray, height: int, width: int) -> SurfaceHits:
        """Cast one ray through every pixel centre.

        Args:
            extrinsic: (4, 4) world→camera.
            intrinsic: (3, 3) pixel intrinsics.
            height, width: image size.

        Returns:
            The :class:`SurfaceHits` of the view.
        """
        rot, trans = extrinsic[:3, :3], extrinsic[:3, 3]
        centre = (-rot.T @ trans).astype(np.float32)
        # World directions with camera-frame z = 1, so that t_hit is the depth.
        dirs = apply_linear(rot.T.astype(np.float32), self._camera_rays(intrinsic, height, width))
        rays = np.empty((height * width, 6), dtype=np.float32)
        rays[:, :3] = centre
        rays[:, 3:] = dirs
        result = self._scene.cast_rays(self._o3d.core.Tensor.from_numpy(rays))
        t_hit = result["t_hit"].numpy()
        idx = np.nonzero(np.isfinite(t_hit))[0]
        prim = result["primitive_ids"].numpy()[idx].astype(np.int64)
        bary = result["primitive_uvs"].numpy()[idx]
        geo_n = result["primitive_normals"].numpy()[idx]
        t = t_hit[idx]
        d = dirs[idx]
        points = centre + d * t[:, None]
        corner = self.geometry.corner_normals[prim]  # (N, 3, 3)
        w1, w2 = bary[:, 0:1], bary[:, 1:2]
        normals = (1 - w1 - w2) * corner[:, 0] + w1 * corner[:, 1] + w2 * corner[:, 2]
        facing = np.where(np.einsum("ij,ij->i", geo_n, d) > 0, np.float32(-1), np.float32(1))
        normals *= (facing / np.maximum(np.sqrt(np.einsum("ij,ij->i", normals, normals)), 1e-12))[:, None]
        to_camera = d * (-1.0 / np.sqrt(np.einsum("ij,ij->i", d, d)))[:, None]
        depth = np.zeros(height * width, dtype=np.float32)
        depth[idx] = t
        material = np.full(height * width, -1, dtype=np.int32)
        material[idx] = self.geometry.triangle_material[prim]
        return SurfaceHits(
            depth=depth.reshape(height, width),
            material=material.reshape(height, width),
            points=points,
            normals=normals,
            to_camera=to_camera,
            footprint=t / np.float32(intrinsic[0, 0]),
        )

    def light_visibility(self, points: np.ndarray, normals: np.ndarray, directions: np.ndarray,
                         lit: np.ndarray) -> np.ndarray:
        """Cast shadows: 1 where nothing lies between a surface point and a directional light.

        One occlusion ray (open3d ``test_occlusions``) per point and light that faces it, from the point moved
        ``shadow_offset_mm`` along its normal, towards the light.

        Args:
            points: (N, 3) world hit points, mm.
            normals: (N, 3) unit shading normals.
            directions: (K, 3) unit vectors towards the lights.
            lit: (N, K) bool, the pairs to test (n·l > 0); the others get 0.

        Returns:
            (N, K) float32 in {0, 1}.
        """
        out = np.zeros(lit.shape, dtype=np.float32)
        pi, li = np.nonzero(lit)
        if pi.size == 0:
            return out
        rays = np.empty((pi.size, 6), dtype=np.float32)
        rays[:, :3] = points[pi] + normals[pi] * np.float32(self.settings.shadow_offset_mm)
        rays[:, 3:] = directions[li]
        hit = self._scene.test_occlusions(self._o3d.core.Tensor.from_numpy(rays)).numpy()
        out[pi, li] = np.where(hit, np.float32(0), np.float32(1))
        return out

    def ambient_occlusion(self, points: np.ndarray, normals: np.ndarray) -> np.ndarray:
        """Ambient scale ``1 − ao_strength · f``, f the fraction of ``ao_rays`` hemisphere rays blocked within
        ``ao_distance_mm``.

        The rays follow one fixed cosine-weighted pattern (a Fibonacci disc lifted onto the hemisphere) in a
        tangent frame built from the normal alone, so the term is a function of the surface point and normal:
        the same in every view (no per-view Monte-Carlo noise, which MVS would have to ignore).

        Args:
            points: (N, 3) world hit points, mm.
            normals: (N, 3) unit shading normals.

        Returns:
            (N,) float32 in [1 − ao_strength, 1].
        """
        count = int(self.settings.ao_rays)
        if count <= 0 or len(points) == 0:
            return np.ones(len(points), dtype=np.float32)
        i = np.arange(count) + 0.5
        r = np.sqrt(i / count)
        phi = i * np.pi * (3.0 - np.sqrt(5.0))
        local = np.stack([r * np.cos(phi), r * np.sin(phi), np.sqrt(1.0 - r * r)], axis=1).astype(np.float32)
        helper = np.where(np.abs(normals[:, 2:3]) < 0.9, np.float32([[0, 0, 1]]), np.float32([[1, 0, 0]]))
        tangent = np.cross(normals, helper)
        tangent /= np.maximum(np.linalg.norm(tangent, axis=1, keepdims=True), 1e-12)
        bitangent = np.cross(normals, tangent)
        dirs = (local[None, :, 0:1] * tangent[:, None] + local[None, :, 1:2] * bitangent[:, None]
                + local[None, :, 2:3] * normals[:, None])  # (N, R, 3)
        rays = np.empty((len(points), count, 6), dtype=np.float32)
        rays[:, :, :3] = (points + normals * np.float32(self.settings.shadow_offset_mm))[:, None]
        rays[:, :, 3:] = dirs
        hit = self._scene.test_occlusions(self._o3d.core.Tensor.from_numpy(rays.reshape(-1, 6)),
                                          tfar=float(self.settings.ao_distance_mm)).numpy()
        blocked = hit.reshape(len(points), count).mean(axis=1, dtype=np.float32)
        return np.float32(1.0) - np.float32(self.settings.ao_strength) * blocked

    def render(self, extrinsic: np.ndarray, intrinsic: np.ndarray, height: int, width: int,
               noise: Sequence[np.random.Generator] | None, camera: CameraParams | None = None) -> ViewRender:
        """Cast and shade one view under every lighting condition.

        Args:
            extrinsic, intrinsic, height, width: as :meth:`cast`.
            noise: one generator per lighting condition for the sensor noise, or None for noise-free images.
            camera: the view's camera model (``--photometric``, :func:`ramvsnet.synth.photometric.develop`),
                or None for the ideal display curve with ``noise_sigma`` display noise.

        Returns:
            The :class:`ViewRender`.
        """
        hits = self.cast(extrinsic, intrinsic, height, width)
        mat = hits.material.reshape(-1)
        idx = np.nonzero(mat >= 0)[0]
        m = mat[idx]
        table = self.geometry.materials
        albedo = np.power(sample_albedo(self.geometry, hits.points, hits.normals, m, hits.footprint), np.float32(2.2))
        albedo *= np.float32(self.settings.exposure)
        n, v = hits.normals, hits.to_camera
        ks = table.specular[m] * np.float32(self.settings.exposure)
        shin = table.shininess[m]
        lights = self.lighting
        images = np.empty((lights.count, height * width, 3), dtype=np.uint8)
        background = np.asarray(self.settings.background, dtype=np.float32)
        n_dot_v = n[:, 0] * v[:, 0] + n[:, 1] * v[:, 1] + n[:, 2] * v[:, 2]
        count, per = lights.directions.shape[:2]
        directions = lights.directions.reshape(-1, 3)  # (L·K, 3), all lights of all conditions at once
        weights = lights.intensities.reshape(-1)
        cos_l = apply_linear(directions, n)  # (N, L·K)
        # Blinn half vector h = (v + l)/|v + l|: n·h = (n·v + n·l)/sqrt(2 + 2 v·l) for unit v, l.
        cos_h = (n_dot_v[:, None] + cos_l) / np.sqrt(np.maximum(2.0 + 2.0 * apply_linear(directions, v), 1e-12))
        lobe = np.exp(shin[:, None] * np.log(np.clip(cos_h, 1e-6, 1.0)))
        lobe[cos_l <= 0] = 0.0
        diffuse = np.maximum(cos_l, 0.0)
        ambient: np.ndarray | float = lights.ambient
        if self.settings.shadows:
            visible = self.light_visibility(hits.points, n, directions, cos_l > 0)
            diffuse *= visible
            lobe *= visible
            ambient = self.ambient_occlusion(hits.points, n)[:, None] * lights.ambient
        irradiance_all = (diffuse * weights).reshape(-1, count, per).sum(axis=2) + ambient
        specular_all = (lobe * weights).reshape(-1, count, per).sum(axis=2) * ks[:, None]  # (N, L)
        for light in range(lights.count):  # a loop over the few (≤ 16) lighting conditions
            irradiance = irradiance_all[:, light]
            radiance = albedo * irradiance[:, None]
            radiance += specular_all[:, light, None]
            if camera is not None:
                linear = np.empty((height * width, 3), dtype=np.float32)
                linear[:] = np.power(background, np.float32(2.2))
                linear[idx] = radiance
                unit = None if noise is None else _sensor_noise(noise[light], linear.shape, 1.0)
                images[light] = develop(linear.reshape(height, width, 3), camera, intrinsic,
                                        None if unit is None else unit.reshape(height, width, 3)).reshape(-1, 3)
                continue
            display = np.empty((height * width, 3), dtype=np.float32)
            display[:] = background
            display[idx] = np.power(np.clip(radiance, 0.0, 1.0), np.float32(1 / 2.2))
            if noise is not None:
                display += _sensor_noise(noise[light], display.shape, self.settings.noise_sigma)
            np.maximum(display, 0.0, out=display)
            images[light] = cv2.convertScaleAbs(display, alpha=255.0)  # rounds and saturates at 255
        return ViewRender(hits, images.reshape(lights.count, height, width, 3))


def _sensor_noise(rng: np.random.Generator, shape: tuple[int, ...], sigma: float) -> np.ndarray:
    """Zero-mean noise of standard deviation ``sigma``: the sum of two uniform bytes, centred (a triangular
    distribution, close to Gaussian within ±2.4σ), 5× cheaper to draw than ``standard_normal``."""
    count = int(np.prod(shape))
    raw = np.frombuffer(rng.bytes(2 * count), dtype=np.uint8).reshape(2, count)
    total = raw[0].astype(np.float32) + raw[1]
    std = np.sqrt(2 * (256.0**2 - 1) / 12.0)
    return ((total - 255.0) * np.float32(sigma / std)).reshape(shape)
