"""The region vocabulary: ids, names, colours and the overlap rule of the per-pixel regions.

One definition for everything that speaks of regions: ``synth`` and ``sample`` (which masks they write),
evaluation (the per-region depth metrics), the Rerun recorder (segmentation classes and their colours) and the
Viser viewer (labels, point colours, per-region statistics).

A scene folder may hold two masks per view, ``regions/<id:08d>_boundary.png`` and
``regions/<id:08d>_textureless.png`` (uint8, 0 or 255; docs/FOLDERS.md, "Regions"). Every pixel belongs to
exactly one region:

====  ===============  ==================================================================================
 id   name             pixels
====  ===============  ==================================================================================
 0    ``other``        in neither mask: textured interior
 1    ``boundary``     in the boundary mask: within 2 px of a depth discontinuity (> 2 % relative jump)
 2    ``textureless``  in the textureless mask and not in the boundary mask
====  ===============  ==================================================================================

**Overlap rule: boundary wins.** A pixel in both masks is a boundary pixel; :data:`PRECEDENCE` lists the regions
in the order that decides. The masks that ``synth`` and ``sample motorcycle`` write never overlap (their
textureless masks already leave out every boundary pixel), so the rule matters only for masks made elsewhere.

The ids are the label values of :func:`region_labels` and the class ids of the recordings' ``SegmentationImage``;
the colours are RGB for point clouds and labels (the recorder overlays the masks with :data:`OVERLAY_ALPHA` and
leaves ``other`` transparent).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "BOUNDARY",
    "MASKED_REGIONS",
    "OTHER",
    "OVERLAY_ALPHA",
    "PRECEDENCE",
    "REGIONS",
    "REGION_COLOURS",
    "REGION_NAMES",
    "TEXTURELESS",
    "Region",
    "exclusive_masks",
    "region_labels",
]


@dataclass(frozen=True)
class Region:
    """One region of the vocabulary.

    Attributes:
        id: label value and segmentation class id (0 = other).
        name: the name in metrics, entity paths and mask file names (``regions/<id>_<name>.png``).
        colour: (R, G, B) uint8 colour in the viewer and the recordings.
        description: which pixels it holds, in a few words.
    """

    id: int
    name: str
    colour: tuple[int, int, int]
    description: str


OTHER = Region(0, "other", (160, 160, 160), "neither boundary nor textureless: textured interior")
BOUNDARY = Region(1, "boundary", (255, 170, 0), "within 2 px of a depth discontinuity (> 2 % relative jump)")
TEXTURELESS = Region(2, "textureless", (40, 120, 255), "constant-albedo surface away from edges, not boundary")

#: Every region, indexed by id.
REGIONS: tuple[Region, ...] = (OTHER, BOUNDARY, TEXTURELESS)
#: The regions that a scene stores as mask files (``other`` is what neither mask holds).
MASKED_REGIONS: tuple[Region, ...] = (BOUNDARY, TEXTURELESS)
#: The overlap rule as an order: a pixel belongs to the first region whose mask holds it (``other`` holds all).
#: Also the order in which evaluation reports the regions.
PRECEDENCE: tuple[Region, ...] = (BOUNDARY, TEXTURELESS, OTHER)
#: Names by id.
REGION_NAMES: tuple[str, ...] = tuple(region.name for region in REGIONS)
#: (3, 3) uint8 RGB colour by id: ``REGION_COLOURS[labels]`` colours a label image or labelled points.
REGION_COLOURS: np.ndarray = np.array([region.colour for region in REGIONS], dtype=np.uint8)
#: Alpha (0–255) of the mask overlays in recordings.
OVERLAY_ALPHA = 160

assert all(region.id == index for index, region in enumerate(REGIONS))


def exclusive_masks(textureless: np.ndarray, boundary: np.ndarray) -> dict[str, np.ndarray]:
    """The three disjoint region masks under the overlap rule.

    Args:
        textureless, boundary: (...) bool masks of the same shape (any values: nonzero = in the mask), in the
            order a scene folder's views hold them.

    Returns:
        {name: (...) bool} for every region in :data:`PRECEDENCE` order: ``boundary`` as given, ``textureless``
        without the boundary pixels, ``other`` = neither. Every pixel is True in exactly one of them.
    """
    boundary, textureless = np.asarray(boundary, dtype=bool), np.asarray(textureless, dtype=bool)
    if boundary.shape != textureless.shape:
        raise ValueError(f"the masks differ in shape: boundary {boundary.shape}, textureless {textureless.shape}")
    return {BOUNDARY.name: boundary, TEXTURELESS.name: textureless & ~boundary, OTHER.name: ~boundary & ~textureless}


def region_labels(textureless: np.ndarray | None, boundary: np.ndarray | None, size: tuple[int, ...]) -> np.ndarray:
    """(H, W) uint8 region id per pixel (:data:`REGIONS`) under the overlap rule; ``other`` where a mask is None.

    Args:
        textureless, boundary: (H, W) bool masks, or None when the scene has none.
        size: (H, W), the shape of the labels.
    """
    labels = np.full(size, OTHER.id, dtype=np.uint8)
    for region, mask in ((TEXTURELESS, textureless), (BOUNDARY, boundary)):  # reverse precedence: the winner last
        if mask is not None:
            labels[np.asarray(mask, dtype=bool)] = region.id
    return labels
