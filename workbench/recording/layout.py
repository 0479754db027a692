"""Entity paths and timelines of a ramvsnet Rerun recording (documented in docs/RECORDING.md).

World space (scene units, DTU: millimetres)::

    world                                  ViewCoordinates RDF (static)
    world/points                           Points3D: the fused cloud (points.ply), static
    world/mesh                             Mesh3D: the mesh (mesh.ply), static
    world/cameras/{view:08d}               Transform3D (camera → world) + Pinhole (K, W×H, RDF)
    world/cameras/{view:08d}/image         EncodedImage: the reference image (images/{view}.png)
    world/cameras/{view:08d}/depth         DepthImage: the final depth (depth/{view}.pfm), meter = 1 scene unit
    world/cameras/{view:08d}/confidence    Image (float32, [0, 1])
    world/cameras/{view:08d}/gt_depth      DepthImage: GT depth on the run's grid (when the scene has it)
    world/cameras/{view:08d}/error         DepthImage (turbo colour map): |depth − GT|, 0 where GT is unknown
    world/cameras/{view:08d}/regions/{boundary,textureless}   SegmentationImage (class 1, 2)
    world/cameras/{view:08d}/regions/occluded   SegmentationImage (class 3): GT point hidden from a source view

Per stage s (on the stage's own grid, H_s × W_s)::

    volumes/{view:08d}/prob        Tensor (D_s, H_s, W_s), float16, dims (hypothesis, height, width)
    volumes/{view:08d}/sdf         Tensor (D_s, H_s, W_s), float16 (absent for casmvsnet)
    volumes/{view:08d}/depth       DepthImage: the stage's depth (θ-fused, or the expectation for casmvsnet)
    volumes/{view:08d}/confidence  Image (float32): the stage's photometric confidence
    volumes/{view:08d}/error       DepthImage: |stage depth − GT subsampled to the stage grid|

Training recordings: ``train/{name}`` Scalars on the ``step`` timeline.
"""

from __future__ import annotations

from ramvsnet.regions import MASKED_REGIONS

__all__ = [
    "APPLICATION_ID", "CAMERAS", "MESH", "MISSED_CLASS", "MISSED_COLOUR", "OCCLUDED_CLASS", "OCCLUDED_COLOUR",
    "POINTS", "REGION_CLASSES", "STAGE",
    "STEP", "TRAIN", "VIEW", "VOLUMES",
    "WORLD", "camera", "camera_child", "train_scalar", "volume",
]

#: The Rerun application id of every ramvsnet recording.
APPLICATION_ID = "ramvsnet"

#: Timelines.
STAGE = "stage"
VIEW = "view"
STEP = "step"

WORLD = "world"
POINTS = "world/points"
MESH = "world/mesh"
CAMERAS = "world/cameras"
VOLUMES = "volumes"
TRAIN = "train"
#: The recording's root: its one AnnotationContext (region, occlusion and window-miss classes) is logged here, so the
#: SegmentationImages under ``world/cameras`` and ``volumes`` both find it.
ANNOTATIONS = "/"

#: Class ids of the region masks (SegmentationImage), with the AnnotationContext logged at :data:`ANNOTATIONS`: the
#: ids of :mod:`ramvsnet.regions` (boundary 1, textureless 2; 0 = other).
REGION_CLASSES: dict[str, int] = {region.name: region.id for region in MASKED_REGIONS}


def camera(view: int) -> str:
    """``world/cameras/{view:08d}``: Transform3D and Pinhole of a reference view."""
    return f"{CAMERAS}/{view:08d}"


def camera_child(view: int, name: str) -> str:
    """An image under the view's camera: ``image``, ``depth``, ``confidence``, ``gt_depth``, ``error``,
    ``regions/boundary``, ``regions/textureless``."""
    return f"{camera(view)}/{name}"


def volume(view: int, name: str) -> str:
    """A per-stage entity of a view: ``prob``, ``sdf``, ``depth``, ``confidence``, ``kept_mass`` (runs with distance
    volumes: the probability mass of the planes θ-fusion kept), ``error``, ``missed`` (scenes with GT depth: the
    pixels whose GT lies outside the stage's hypothesis window, :data:`MISSED_CLASS`)."""
    return f"{VOLUMES}/{view:08d}/{name}"


def train_scalar(name: str) -> str:
    """``train/{name}``: one scalar series of a training recording."""
    return f"{TRAIN}/{name}"

#: Class id and colour of the occlusion overlay: pixels whose GT point some of the view's source views cannot see
#: (:mod:`ramvsnet.evaluation.visibility`), in the same AnnotationContext as the regions.
OCCLUDED_CLASS = 3
OCCLUDED_COLOUR = (190, 60, 220)

#: Class id and colour of the per-stage overlay ``volume(view, "missed")``: pixels whose GT depth lies outside the
#: stage's hypothesis window [d_0, d_{D−1}], which no later stage can recover (``eval``'s ``stages`` block pools
#: them: :mod:`ramvsnet.evaluation.stage_depth`).
MISSED_CLASS = 4
MISSED_COLOUR = (255, 255, 255)
