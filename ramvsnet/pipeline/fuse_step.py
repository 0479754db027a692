"""``fuse``: a run folder's depth maps → one coloured point cloud, RUN/points.ply."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from ramvsnet.config_checks import check_field_types
from ramvsnet.errors import InputError

if TYPE_CHECKING:
    from ramvsnet.pointcloud.fusion import FusedCloud, FusionConfig

__all__ = ["FuseConfig", "FuseResult", "fuse"]

#: The option each field of :class:`FuseConfig` is named by in errors (``progress`` has none).
_FUSE_OPTIONS = {"theta": "--theta", "min_confidence": "--conf", "min_views": "--min-views",
                 "max_reproj_px": "--reproj", "max_rel_depth": "--rel-depth", "num_sources": "--sources",
                 "dynamic": "--dynamic"}


@dataclass(frozen=True)
class FuseConfig:
    """Options of :func:`fuse` (those of ``ramvsnet fuse``; the option each field is named after in errors).

    Attributes:
        theta: re-fuse every view's depth with this θ in (0, 1] from RUN/volumes/ first, or None to fuse depth/ as
            written (``--theta``).
        min_confidence: keep pixels with confidence ≥ this, in [0, 1] (``--conf``).
        min_views: source views that must agree, ≥ 1 (``--min-views``).
        max_reproj_px: round-trip reprojection error below this, pixels, finite > 0 (``--reproj``).
        max_rel_depth: relative depth difference below this, finite > 0 (``--rel-depth``).
        num_sources: source views checked per view, ≥ 1 (``--sources``).
        dynamic: the D2HC-RMVSNet ladder of levels instead of the single static level (``--dynamic``).
        progress: show a progress bar (``--quiet`` turns it off).

    Raises:
        InputError: on construction, for a value the command line refuses or one not of the field's type (a string
            for a number, a float for a count, a string for a flag), naming its option.
    """

    theta: float | None = None
    min_confidence: float = 0.5
    min_views: int = 3
    max_reproj_px: float = 1.0
    max_rel_depth: float = 0.01
    num_sources: int = 10
    dynamic: bool = False
    progress: bool = True

    def __post_init__(self) -> None:
        check_field_types(self, _FUSE_OPTIONS)
        # written so that NaN fails every test (a comparison with NaN is False)
        if self.theta is not None and not 0 < self.theta <= 1:
            raise InputError("--theta", "", f"must lie in (0, 1], got {self.theta:g}")
        if not 0 <= self.min_confidence <= 1:
            raise InputError("--conf", "", f"must lie in [0, 1], got {self.min_confidence:g}")
        for option, count in (("--min-views", self.min_views), ("--sources", self.num_sources)):
            if count < 1:
                raise InputError(option, "", "must be ≥ 1")
        for option, value in (("--reproj", self.max_reproj_px), ("--rel-depth", self.max_rel_depth)):
            if not (math.isfinite(value) and value > 0):
                raise InputError(option, "", f"must be a finite number > 0, got {value:g}")

    def fusion_config(self) -> FusionConfig:
        """The thresholds as the fusion's own :class:`~ramvsnet.pointcloud.fusion.FusionConfig`."""
        from ramvsnet.pointcloud.fusion import FusionConfig

        return FusionConfig(min_confidence=self.min_confidence, num_sources=self.num_sources, dynamic=self.dynamic,
                            min_views=self.min_views, max_reproj_px=self.max_reproj_px,
                            max_rel_depth=self.max_rel_depth)


@dataclass(frozen=True)
class FuseResult:
    """What :func:`fuse` wrote.

    Attributes:
        path: RUN/points.ply.
        cloud: the fused points (N, 3), colours and the per-view kept masks and depths.
        view_ids: the run's views that were fused.
    """

    path: Path
    cloud: FusedCloud
    view_ids: list[int]


def fuse(run: str | os.PathLike[str], config: FuseConfig | None = None) -> FuseResult:
    """Fuses the depth maps of the run folder ``run`` into RUN/points.ply (replacing it).

    Keeps pixels with confidence ≥ ``min_confidence`` that ``min_views`` source views confirm (or the dynamic
    ladder), averages the agreeing depths and back-projects them.

    Raises:
        InputError: not a run folder, a missing or malformed depth map, ``theta`` without cached volumes, or no pixel
            passing the checks.
    """
    from ramvsnet.inference.run_folder import RunFolder
    from ramvsnet.io.output_path import check_output_file
    from ramvsnet.pointcloud.fusion import fuse_views
    from ramvsnet.pointcloud.ply import write_points
    from ramvsnet.pointcloud.run_views import load_run_views

    config = FuseConfig() if config is None else config
    run_folder = RunFolder.open(Path(run))
    check_output_file(run_folder.points_path, "RUN")  # before any work: a read-only run, a folder there
    theta = config.theta
    depth_of = None
    if theta is not None:  # θ re-fusion runs the network's rule in torch; plain fusion never imports torch
        from ramvsnet.pointcloud.refusion import refuse_view

        depth_of = lambda view: refuse_view(run_folder, view, theta)  # noqa: E731
    views = load_run_views(run_folder, depth_of)
    cloud = fuse_views(views, config.fusion_config(), progress=config.progress)
    if len(cloud.points) == 0:
        raise InputError(run_folder.root, "points", "no pixel passed the photometric and geometric checks; "
                                                    "lower --conf or --min-views, or check the cams")
    write_points(run_folder.points_path, cloud.points, cloud.colors)
    return FuseResult(path=run_folder.points_path, cloud=cloud, view_ids=list(views.view_ids))
