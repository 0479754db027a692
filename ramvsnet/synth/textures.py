"""Real photographs and materials shipped by scikit-image, prepared as tileable texture pyramids.

Each texture is an (H, W, 3) float32 albedo in [0, 1] (gray materials repeated to 3 channels, to be tinted per
object), with a mip pyramid (level l halves level l−1 with ``cv2.pyrDown``) so that distant surfaces are
sampled without aliasing. Textures are addressed with *mirrored repeat*, which tiles any photograph without seams.

All images come from ``skimage.data`` files bundled with the scikit-image wheel (no download). Their origin and
licence, as scikit-image documents them, are kept in :data:`TEXTURE_SOURCES` and copied into every scene's
``scene.json``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["MIP_LEVELS", "TEXTURE_SOURCES", "Texture", "TextureSource", "load_textures"]

#: Number of pyramid levels kept per texture (level 0 = full resolution).
MIP_LEVELS = 4


@dataclass(frozen=True)
class TextureSource:
    """Where a texture comes from.

    Attributes:
        name: the ``skimage.data`` function that returns it.
        kind: ``"material"`` (a tileable surface: bricks, grass, gravel) or ``"photo"``.
        origin: where scikit-image says the image comes from.
        licence: its licence, as scikit-image documents it.
    """

    name: str
    kind: str
    origin: str
    licence: str


#: The textures, in the order their indices refer to.
TEXTURE_SOURCES: tuple[TextureSource, ...] = (
    TextureSource("brick", "material", "CC0Textures Bricks25 (via scikit-image)", "CC0"),
    TextureSource("grass", "material", "DeviantArt linolafett Grass-01 (via scikit-image)", "CC0"),
    TextureSource("gravel", "material", "CC0Textures Gravel04 (via scikit-image)", "CC0"),
    TextureSource("camera", "photo", "photograph by Lav Varshney (via scikit-image)", "CC0"),
    TextureSource("coffee", "photo", "photograph by Rachel Michetti (via scikit-image)", "CC0"),
    TextureSource("chelsea", "photo", "photograph by Stefan van der Walt (via scikit-image)", "CC0"),
    TextureSource("astronaut", "photo", "NASA Great Images, Eileen Collins (via scikit-image)", "public domain"),
    TextureSource("rocket", "photo", "SpaceX photos, DSCOVR launch (via scikit-image)", "public domain"),
    TextureSource("immunohistochemistry", "photo", "CMMI microscopy (via scikit-image)",
                  "no known copyright restrictions"),
)

#: Indices of the tileable materials (used for the ground).
MATERIAL_TEXTURES = tuple(i for i, s in enumerate(TEXTURE_SOURCES) if s.kind == "material")


@dataclass(frozen=True, eq=False)
class Texture:
    """One texture with its mip pyramid.

    Attributes:
        name: the ``skimage.data`` name.
        levels: ``MIP_LEVELS`` arrays (H_l, W_l, 3) float32 albedo in [0, 1]; level l has about 2^-l the size.
    """

    name: str
    levels: tuple[np.ndarray, ...]


def _prepare(image: np.ndarray, kind: str) -> np.ndarray:
    """uint8 gray or RGB(A) → (H, W, 3) float32 albedo, contrast kept but mapped into [0.08, 0.92]."""
    if image.ndim == 2:
        image = np.repeat(image[..., None], 3, axis=2)
    image = image[..., :3].astype(np.float32) / 255.0
    if kind == "material":
        # Stretch the gray materials to a common contrast (their histograms are narrow).
        lo, hi = np.percentile(image, [1.0, 99.0])
        image = np.clip((image - lo) / max(hi - lo, 1e-3), 0.0, 1.0)
    return 0.08 + 0.84 * image


@functools.lru_cache(maxsize=1)
def load_textures() -> tuple[Texture, ...]:
    """Load and prepare every texture of :data:`TEXTURE_SOURCES` (cached; read-only arrays).

    Returns:
        One :class:`Texture` per source, same order.
    """
    import skimage.data

    textures = []
    for source in TEXTURE_SOURCES:
        base = _prepare(getattr(skimage.data, source.name)(), source.kind)
        levels = [base]
        for _ in range(MIP_LEVELS - 1):
            levels.append(cv2.pyrDown(levels[-1]))
        for level in levels:
            level.setflags(write=False)
        textures.append(Texture(source.name, tuple(levels)))
    return tuple(textures)
