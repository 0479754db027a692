"""A camera model between the shaded radiance and the written image (``ramvsnet synth --photometric``).

Without it a synthetic view is an ideal picture: the same exposure and colour balance in every view, noise of one
fixed strength, perfectly sharp, losslessly stored. Real captures differ per view. With the switch on, each view
draws a :class:`CameraParams` and its linear radiance (the shading's output, before the display curve) is
developed as a camera would, in this order::

    x = exposure · vignetting(u, v) · radiance                optics and exposure time, linear
    x = GaussianBlur(x, σ_blur)                               slight defocus
    x = x + sqrt(x / full_well + read²) · z                   shot + read noise (z ≈ N(0, 1)), linear
    x = gains_rgb · x                                         white balance
    display = clip(x, 0, 1)^(1/2.2) → uint8 → JPEG(quality) → decoded uint8

with vignetting ``1 − s · (1 − cos⁴θ)``, θ the angle of the pixel's ray to the principal axis (from the view's
intrinsics) and s the strength. Ranges (see :func:`draw_camera_params`; docs/SYNTH.md lists them):

- exposure: log-normal, σ_log = 0.15, clipped to [0.7, 1.3] (±30 %);
- white balance: independent per-channel gains, uniform in [0.92, 1.08] (±8 %);
- full well: log-uniform in [1000, 10000] electrons at full scale (shot noise); read noise: uniform in
  [0.0005, 0.004] of full scale;
- vignetting strength s: uniform in [0, 1] (a cos⁴ falloff of up to 44 % in the corners of the DTU rig's 49°
  field of view);
- defocus σ: uniform in [0, 0.8] px at 512 px width, scaled with the width;
- JPEG quality: integer, uniform in [75, 95] (``cv2.imencode``/``imdecode``; the decoded pixels are written).

The parameters are one camera's per view (shared by its lightings); the noise is drawn per view and lighting.
GT depth, masks and points are not affected.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np

__all__ = [
    "BLUR_SIGMA_PX_AT_512",
    "EXPOSURE_RANGE",
    "FULL_WELL_RANGE",
    "GAIN_RANGE",
    "JPEG_QUALITY_RANGE",
    "READ_NOISE_RANGE",
    "CameraParams",
    "develop",
    "draw_camera_params",
    "vignetting",
]

#: Exposure multiplier: exp(N(0, EXPOSURE_LOG_SIGMA)) clipped to this range.
EXPOSURE_RANGE = (0.7, 1.3)
EXPOSURE_LOG_SIGMA = 0.15
#: White-balance gain per channel, uniform.
GAIN_RANGE = (0.92, 1.08)
#: Electrons at full scale (log-uniform): shot-noise variance of a linear value x is x / full_well.
FULL_WELL_RANGE = (1000.0, 10000.0)
#: Read-noise standard deviation, fraction of full scale (uniform).
READ_NOISE_RANGE = (0.0005, 0.004)
#: Vignetting strength s (uniform): 1 − s(1 − cos⁴θ).
VIGNETTING_RANGE = (0.0, 1.0)
#: Defocus blur σ in pixels at 512 px width (uniform; scaled by width / 512).
BLUR_SIGMA_PX_AT_512 = (0.0, 0.8)
#: JPEG quality (integer, inclusive).
JPEG_QUALITY_RANGE = (75, 95)


@dataclass(frozen=True)
class CameraParams:
    """One view's camera.

    Attributes:
        exposure: multiplier of the linear radiance.
        gains: (r, g, b) white-balance gains.
        full_well: electrons at full scale (shot noise).
        read_noise: read-noise standard deviation, fraction of full scale.
        vignetting: strength s of the cos⁴ falloff, in [0, 1].
        blur_sigma_px: Gaussian defocus σ in pixels at this image size (0 = sharp).
        jpeg_quality: JPEG quality 0–100.
    """

    exposure: float
    gains: tuple[float, float, float]
    full_well: float
    read_noise: float
    vignetting: float
    blur_sigma_px: float
    jpeg_quality: int

    def as_json(self) -> dict:
        """The parameters as a JSON-ready dict (rounded for scene.json)."""
        out = asdict(self)
        for key, value in out.items():
            if isinstance(value, float):
                out[key] = round(value, 6)
        out["gains"] = [round(g, 6) for g in self.gains]
        return out


def draw_camera_params(rng: np.random.Generator, width: int) -> CameraParams:
    """Draw one view's :class:`CameraParams` (ranges in the module docstring) for an image ``width`` px wide."""
    log_lo, log_hi = np.log(EXPOSURE_RANGE[0]), np.log(EXPOSURE_RANGE[1])
    exposure = float(np.exp(np.clip(rng.normal(0.0, EXPOSURE_LOG_SIGMA), log_lo, log_hi)))
    gains = tuple(float(g) for g in rng.uniform(*GAIN_RANGE, size=3))
    full_well = float(np.exp(rng.uniform(np.log(FULL_WELL_RANGE[0]), np.log(FULL_WELL_RANGE[1]))))
    read_noise = float(rng.uniform(*READ_NOISE_RANGE))
    strength = float(rng.uniform(*VIGNETTING_RANGE))
    blur = float(rng.uniform(*BLUR_SIGMA_PX_AT_512)) * width / 512.0
    quality = int(rng.integers(JPEG_QUALITY_RANGE[0], JPEG_QUALITY_RANGE[1] + 1))
    return CameraParams(exposure, gains, full_well, read_noise, strength, blur, quality)  # type: ignore[arg-type]


def vignetting(intrinsic: np.ndarray, height: int, width: int, strength: float) -> np.ndarray:
    """(H, W) float32 ``1 − strength · (1 − cos⁴θ)``, θ the angle of pixel (u, v)'s ray to the principal axis.

    Args:
        intrinsic: (3, 3) pixel intrinsics (f_x, f_y, c_x, c_y are used).
        height, width: image size.
        strength: s in [0, 1].
    """
    v, u = np.mgrid[0:height, 0:width].astype(np.float64)
    tan2 = ((u - intrinsic[0, 2]) / intrinsic[0, 0]) ** 2 + ((v - intrinsic[1, 2]) / intrinsic[1, 1]) ** 2
    cos4 = 1.0 / (1.0 + tan2) ** 2
    return (1.0 - strength * (1.0 - cos4)).astype(np.float32)


def develop(radiance: np.ndarray, params: CameraParams, intrinsic: np.ndarray, unit_noise: np.ndarray | None
            ) -> np.ndarray:
    """Linear radiance → the uint8 image the camera writes (the pipeline of the module docstring).

    Args:
        radiance: (H, W, 3) float32 linear radiance (1 = full scale before exposure).
        params: the view's camera.
        intrinsic: (3, 3) the view's intrinsics (for the vignetting angle).
        unit_noise: (H, W, 3) float32 zero-mean unit-variance noise, or None for no sensor noise.

    Returns:
        (H, W, 3) uint8 RGB, JPEG-decoded.
    """
    height, width = radiance.shape[:2]
    x = radiance * (np.float32(params.exposure) * vignetting(intrinsic, height, width, params.vignetting))[..., None]
    if params.blur_sigma_px > 0.05:
        x = cv2.GaussianBlur(x, (0, 0), params.blur_sigma_px, borderType=cv2.BORDER_REFLECT)
    if unit_noise is not None:
        std = np.sqrt(np.maximum(x, 0.0) * np.float32(1.0 / params.full_well) + np.float32(params.read_noise**2))
        x = x + std * unit_noise
    x *= np.asarray(params.gains, dtype=np.float32)
    display = np.power(np.clip(x, 0.0, 1.0), np.float32(1 / 2.2))
    image = cv2.convertScaleAbs(display, alpha=255.0)  # rounds and saturates
    ok, encoded = cv2.imencode(".jpg", np.ascontiguousarray(image[..., ::-1]),
                               [cv2.IMWRITE_JPEG_QUALITY, int(params.jpeg_quality)])
    if not ok:
        raise RuntimeError("cv2.imencode could not encode a JPEG")
    return np.ascontiguousarray(cv2.imdecode(encoded, cv2.IMREAD_COLOR)[..., ::-1])
