"""The run folder that ``ramvsnet infer`` writes and every later command reads (CONTRACTS.md).

Layout::

    RUN/
      run.json                  RunInfo: model, weights and sha256, theta, views, sizes, timings, version
      depth/00000000.pfm        final depth (theta applied), scene units, at the network's input resolution
      confidence/00000000.pfm   photometric confidence in [0, 1]
      cams/00000000_cam.txt     the camera of that depth map (intrinsics for its resolution, after any resize)
      images/00000000.png       the reference image at that resolution (colours for fusion and the workbench)
      pair.txt                  the scene's view selection
      volumes/00000000.npz      with --save-volumes: prob_stage{s}, sdf_stage{s}, hypo_stage{s}, (D, H_s, W_s)

``cams/``, ``images/`` and ``pair.txt`` make the run self-contained: fusion, meshing and the workbench never need
the scene folder again (evaluation does, for ground truth).
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ramvsnet.errors import InputError
from ramvsnet.io.atomic import atomic_path
from ramvsnet.io.cam_file import CamFile, read_cam_file
from ramvsnet.io.pfm import read_pfm

__all__ = ["RunFolder", "RunInfo", "StageVolumes", "read_volumes", "write_volumes"]

RUN_JSON = "run.json"


@dataclass
class RunInfo:
    """What ``run.json`` holds: everything needed to reproduce and interpret the run.

    Attributes:
        model: "ramvsnet" or "casmvsnet" (the config preset name) .
        weights: path of the weights file used.
        weights_sha256: its SHA-256.
        model_config: the full ModelConfig as a dict.
        theta: the fusion threshold applied to depth/ (CONTRACTS.md).
        num_views: views per reference view, reference included.
        scene: the scene folder the run came from.
        input_size: (H, W) of the scene's images.
        size: (H, W) of the depth maps (after --max-size and padding removal).
        view_ids: the reference views written.
        timings_s: per-phase wall times in seconds (load, forward per view, write).
        package_version: ramvsnet version.
        torch_version: torch version.
        device: device the network ran on.
        precision: "fp32" or "bf16".
        save_volumes: whether volumes/ was written.
    """

    model: str
    weights: str
    weights_sha256: str
    model_config: dict
    theta: float
    num_views: int
    scene: str
    input_size: tuple[int, int]
    size: tuple[int, int]
    view_ids: list[int]
    timings_s: dict[str, float] = field(default_factory=dict)
    package_version: str = ""
    torch_version: str = ""
    device: str = "cpu"
    precision: str = "fp32"
    save_volumes: bool = False

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=2)

    @classmethod
    def from_json(cls, path: Path) -> RunInfo:
        try:
            data = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as error:
            raise InputError(path, "", f"cannot read run description ({error})") from None
        try:
            data["input_size"] = tuple(data["input_size"])
            data["size"] = tuple(data["size"])
            return cls(**data)
        except (KeyError, TypeError) as error:
            raise InputError(path, "", f"not a ramvsnet run description ({error})") from None


@dataclass(frozen=True)
class StageVolumes:
    """The cached volumes of one stage of one view.

    Attributes:
        prob: (D, H_s, W_s) softmax probabilities over hypotheses.
        sdf: (D, H_s, W_s) predicted signed distance in (-1, 1), or None (casmvsnet).
        hypotheses: (D, H_s, W_s) hypothesis depths, scene units.
    """

    prob: np.ndarray
    sdf: np.ndarray | None
    hypotheses: np.ndarray


def write_volumes(path: Path, stages: list[StageVolumes], dtype: np.dtype = np.float16) -> None:
    """Writes one view's per-stage volumes as ``prob_stage{s}``, ``sdf_stage{s}``, ``hypo_stage{s}`` (s from 1).

    Probabilities and distances are stored as ``dtype`` (float16 by default); hypotheses always as float32 since
    float16 cannot hold millimetre depths around 900 to better than 0.5 mm.
    """
    arrays: dict[str, np.ndarray] = {}
    for index, stage in enumerate(stages, start=1):
        arrays[f"prob_stage{index}"] = stage.prob.astype(dtype)
        arrays[f"hypo_stage{index}"] = stage.hypotheses.astype(np.float32)
        if stage.sdf is not None:
            arrays[f"sdf_stage{index}"] = stage.sdf.astype(dtype)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as handle:
            np.savez(handle, **arrays)


def read_volumes(path: Path, last_only: bool = False) -> list[StageVolumes]:
    """Reads what :func:`write_volumes` wrote, as float32 arrays; with ``last_only`` just the final stage (a
    one-element list; the npz members of the other stages are never decompressed)."""
    try:
        with np.load(path) as data:
            count = 0
            while f"prob_stage{count + 1}" in data:
                count += 1
            stages = []
            for index in range(count if last_only else 1, count + 1):
                sdf_key = f"sdf_stage{index}"
                stages.append(StageVolumes(
                    prob=data[f"prob_stage{index}"].astype(np.float32),
                    sdf=data[sdf_key].astype(np.float32) if sdf_key in data else None,
                    hypotheses=data[f"hypo_stage{index}"].astype(np.float32),
                ))
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as error:
        raise InputError(path, "", f"cannot read volumes ({error})") from None
    if not stages:
        raise InputError(path, "prob_stage1", "no volumes in this file")
    return stages


@dataclass(frozen=True)
class RunFolder:
    """Paths into a run folder, and readers for what it holds."""

    root: Path

    @classmethod
    def open(cls, root: str | Path) -> RunFolder:
        """Opens an existing run folder, checking that it is one."""
        run = cls(Path(root))
        if not run.root.is_dir():
            raise InputError(run.root, "", "no such run folder")
        if not (run.root / RUN_JSON).is_file():
            raise InputError(run.root / RUN_JSON, "", "missing; is this a folder written by `ramvsnet infer`?")
        return run

    def info(self) -> RunInfo:
        return RunInfo.from_json(self.root / RUN_JSON)

    def depth_path(self, view: int) -> Path:
        return self.root / "depth" / f"{view:08d}.pfm"

    def confidence_path(self, view: int) -> Path:
        return self.root / "confidence" / f"{view:08d}.pfm"

    def cam_path(self, view: int) -> Path:
        return self.root / "cams" / f"{view:08d}_cam.txt"

    def image_path(self, view: int) -> Path:
        return self.root / "images" / f"{view:08d}.png"

    def volumes_path(self, view: int) -> Path:
        return self.root / "volumes" / f"{view:08d}.npz"

    @property
    def pair_path(self) -> Path:
        return self.root / "pair.txt"

    @property
    def points_path(self) -> Path:
        return self.root / "points.ply"

    @property
    def mesh_path(self) -> Path:
        return self.root / "mesh.ply"

    @property
    def metrics_path(self) -> Path:
        return self.root / "metrics.json"

    def read_depth(self, view: int) -> np.ndarray:
        """(H, W) float32 depth, scene units; raises InputError for a missing file or NaNs."""
        path = self.depth_path(view)
        if not path.is_file():
            raise InputError(path, "", "missing depth map; re-run `ramvsnet infer`")
        depth = read_pfm(path)
        if np.isnan(depth).any():
            raise InputError(path, "depth", f"{int(np.isnan(depth).sum())} NaN values")
        return depth

    def read_confidence(self, view: int) -> np.ndarray:
        path = self.confidence_path(view)
        if not path.is_file():
            raise InputError(path, "", "missing confidence map; re-run `ramvsnet infer`")
        return read_pfm(path)

    def read_cam(self, view: int) -> CamFile:
        return read_cam_file(self.cam_path(view))

    def read_volumes(self, view: int, last_only: bool = False) -> list[StageVolumes]:
        """All stages of the view's cached volumes (or only the last, see :func:`read_volumes`)."""
        path = self.volumes_path(view)
        if not path.is_file():
            raise InputError(path, "", "no cached volumes; re-run `ramvsnet infer --save-volumes`")
        return read_volumes(path, last_only=last_only)
