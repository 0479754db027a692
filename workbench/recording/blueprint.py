"""The default blueprints saved in ramvsnet recordings (what the viewer shows when the file is opened).

A run recording opens on the ``stage`` timeline with, side by side, the 3D world (fused points, mesh, cameras with
their images) and one tab per reference view (up to :data:`MAX_VIEW_TABS`; the others are one click away in the
viewer's entity tree): the image with its region masks, the final depth, confidence and error, and the stage's
probability and distance volumes sliced along the hypothesis axis.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from ramvsnet.regions import MASKED_REGIONS, OVERLAY_ALPHA
from workbench.recording import layout

__all__ = ["MAX_VIEW_TABS", "Eye", "annotation_context", "reference_eye", "run_blueprint"]

#: Opacity of the camera images in the 3D world view.
IMAGE_OPACITY_3D = 0.35

#: Reference views that get their own tab in the default blueprint (a DTU scan has 49; the viewer slows down).
MAX_VIEW_TABS = 8

# Images under a camera that the 3D view leaves out: depth-like maps would be back-projected into point clouds.
_HIDDEN_IN_3D = ("depth", "gt_depth", "error", "confidence", "regions")


@dataclass(frozen=True)
class Eye:
    """Where the 3D view opens: the eye's position, the point it looks at and its up direction (world units)."""

    position: tuple[float, float, float]
    look_target: tuple[float, float, float]
    up: tuple[float, float, float]


def reference_eye(cam, depth: np.ndarray) -> Eye:
    """Looking through a reference camera (``cam`` with ``extrinsic`` world→camera) at its median depth."""
    extrinsic = np.asarray(cam.extrinsic, dtype=np.float64)
    rotation = extrinsic[:3, :3]
    center = -rotation.T @ extrinsic[:3, 3]
    valid = depth[np.isfinite(depth) & (depth > 0)]
    distance = float(np.median(valid)) if valid.size else 1.0
    forward, down = rotation[2], rotation[1]
    return Eye(position=tuple(float(x) for x in center),
               look_target=tuple(float(x) for x in center + distance * forward),
               up=tuple(float(x) for x in -down))


def _volume_view(view: int, name: str, title: str) -> rrb.TensorView:
    """A TensorView on a (hypothesis, height, width) volume: the image plane shown, the hypothesis on a slider;
    the distance volume in a diverging colour map (its logged value range is [−1, 1], 0 at the surface)."""
    mapping = rrb.TensorScalarMapping(colormap="cyantoyellow") if name == "sdf" else None
    return rrb.TensorView(
        origin=layout.volume(view, name), name=title,
        slice_selection=rrb.TensorSliceSelection(width=2, height=1, slider=[0]), scalar_mapping=mapping,
    )


def _view_tab(view: int, has_sdf: bool) -> rrb.Container:
    images = rrb.Spatial2DView(
        origin=layout.camera(view), name=f"{view:08d} image",
        contents=[f"+ {layout.camera_child(view, 'image')}", f"+ {layout.camera_child(view, 'regions')}/**"],
    )
    maps = [rrb.Spatial2DView(origin=layout.camera(view), name=f"{view:08d} {name}",
                              contents=[f"+ {layout.camera_child(view, name)}"])
            for name in ("depth", "confidence", "error")]
    stage_depth = rrb.Spatial2DView(origin=layout.volume(view, "depth"), name=f"{view:08d} stage depth",
                                    contents=["+ $origin/**", f"+ {layout.volume(view, 'missed')}"])
    volumes = [_volume_view(view, "prob", f"{view:08d} probability")]
    if has_sdf:
        volumes.append(_volume_view(view, "sdf", f"{view:08d} distance"))
    return rrb.Grid(images, *maps, stage_depth, *volumes, name=f"view {view}")


def run_blueprint(view_ids: Sequence[int], has_sdf: bool, eye: Eye | None = None) -> rrb.Blueprint:
    """The default blueprint of a run recording.

    Args:
        view_ids: the recorded reference views, in order.
        has_sdf: whether distance volumes were recorded (ramvsnet, not casmvsnet).
        eye: where the 3D view opens (:func:`reference_eye`: through the first reference camera); None: Rerun's
            default framing of the whole scene.
    """
    hidden = [f"- {layout.camera_child(v, name)}/**" for v in view_ids for name in _HIDDEN_IN_3D]
    controls = None if eye is None else rrb.EyeControls3D(kind=rrb.Eye3DKind.Orbital, position=eye.position,
                                                          look_target=eye.look_target, eye_up=eye.up)
    # Translucent camera images in 3D: the view opens through the first camera, whose own image would otherwise
    # cover the points it studies (the 2D views keep them opaque).
    translucent = {layout.camera_child(v, "image"): rr.EncodedImage.from_fields(opacity=IMAGE_OPACITY_3D)
                   for v in view_ids}
    world = rrb.Spatial3DView(origin=layout.WORLD, name="world", contents=[f"+ {layout.WORLD}/**", *hidden],
                              eye_controls=controls, overrides=translucent)
    tabs = [_view_tab(v, has_sdf) for v in view_ids[:MAX_VIEW_TABS]]
    body = rrb.Horizontal(world, rrb.Tabs(*tabs), column_shares=[2, 3]) if tabs else world
    return rrb.Blueprint(body, rrb.TimePanel(timeline=layout.STAGE), collapse_panels=False)


def annotation_context() -> rr.AnnotationContext:
    """Labels and colours of the region-mask classes (:mod:`ramvsnet.regions`; class 0 is transparent), of the
    occlusion overlay (:data:`layout.OCCLUDED_CLASS`) and of the per-stage window misses
    (:data:`layout.MISSED_CLASS`)."""
    colours = {region.name: (*region.colour, OVERLAY_ALPHA) for region in MASKED_REGIONS}
    return rr.AnnotationContext([(0, "other", (0, 0, 0, 0))]
                                + [(cid, name, colours[name]) for name, cid in layout.REGION_CLASSES.items()]
                                + [(layout.OCCLUDED_CLASS, "occluded", (*layout.OCCLUDED_COLOUR, OVERLAY_ALPHA)),
                                   (layout.MISSED_CLASS, "GT outside the stage's window",
                                    (*layout.MISSED_COLOUR, OVERLAY_ALPHA))])
