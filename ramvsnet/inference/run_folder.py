"""The run folder that ``ramvsnet infer`` writes and every later command reads (docs/FOLDERS.md).

Layout::

    RUN/
      run.json                  RunInfo: model, weights and sha256, theta, views, sizes, timings, version
      depth/00000000.pfm        final depth (theta applied), scene units, at the network's input resolution
      confidence/00000000.pfm   photometric confidence in [0, 1]
      kept_mass/00000000.pfm    with distance volumes: probability mass of the planes θ-fusion kept (last stage)
      cams/00000000_cam.txt     the camera of that depth map (intrinsics for its resolution, after any resize)
      images/00000000.png       the reference image at that resolution (colours for fusion and the workbench)
      pair.txt                  the scene's view selection
      volumes/00000000.npz      with --save-volumes: prob_stage{s}, sdf_stage{s}, hypo_stage{s}, (D, H_s, W_s)

``cams/``, ``images/`` and ``pair.txt`` make the run self-contained: fusion, meshing and the workbench never need
the scene folder again (evaluation does, for ground truth).

:meth:`RunFolder.read_depth` and :meth:`RunFolder.read_confidence` check each map against run.json: one channel
(``Pf``), (H, W) = ``size``, else one InputError line naming the file. Each call parses run.json (about 0.2 ms)
unless the caller passes ``size``.

Volumes files are checked before any array data is read (:func:`volumes_layout`): the ``.npy`` header of every
member (shape, dtype, declared size against the member's uncompressed size in the zip directory), the stages'
shapes against each other and against run.json (stage s of S at ``ceil(size / 2^(S−s))``, the last at ``size``;
the planes per stage against ``model_config["num_hypotheses"]`` when run.json has it, else at most
:data:`MAX_HYPOTHESES`). So a file whose arrays disagree, whose header declares terabytes, or whose member
inflates far beyond what the run needs is one InputError line naming the file and the array, never a traceback or
an allocation.
"""

from __future__ import annotations

import json
import math
import re
import threading
import zipfile
import zlib
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import MISSING, asdict, dataclass, field, fields
from pathlib import Path

import numpy as np

from ramvsnet.errors import InputError
from ramvsnet.inference.config import checked_upscale, checked_upscale_at
from ramvsnet.io.atomic import atomic_path
from ramvsnet.io.cam_file import CamFile, read_cam_file
from ramvsnet.io.pfm import read_pfm

__all__ = ["MAX_HYPOTHESES", "MAX_SDF_MAGNITUDE", "RunFolder", "RunInfo", "StageVolumes", "VolumesLayout",
           "checked_map", "read_volumes", "read_window", "stage_sizes", "volumes_layout", "write_volumes"]

RUN_JSON = "run.json"
#: Most hypotheses a stage of a volumes file may declare when run.json does not say how many the run used (a bound
#: against hostile files; MVS networks use at most a few hundred).
MAX_HYPOTHESES = 1024
#: Largest |S| that readers turn back into a distance with atanh: cached S is float16, which rounds values near ±1
#: to exactly ±1 (an infinite distance), so S is clipped to ±(1 − 1e-6) first (atanh of that ≈ 7.25 τ).
MAX_SDF_MAGNITUDE = 1.0 - 1e-6
_VOLUME_MEMBER = re.compile(r"^(prob|sdf|hypo)_stage([1-9][0-9]{0,2})\.npy$")
_VOLUME_ITEMSIZES = (2, 4, 8)  # float16, float32, float64
#: numpy parses a .npy header with ``ast.literal_eval``, and CPython 3.11 before 3.11.8 keeps the AST constructor's
#: recursion depth per interpreter, not per thread: two threads parsing at once can raise a spurious
#: "SystemError: AST constructor recursion depth mismatch" (python/cpython#106905). Views are read in threads
#: (``ramvsnet.io.parallel_reads``), so every header parse of this module takes this lock; the data is read
#: outside it.
_NPY_HEADER_LOCK = threading.Lock()


#: Largest depth-map side run.json may record (a bound against hostile files; larger than any image format's).
MAX_RUN_SIDE = 1 << 16
_JSON_NAMES = {str: "string", dict: "object", bool: "true or false"}


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _json_type(value: object) -> str:
    return {str: "a string", dict: "an object", list: "a list", bool: "true or false", int: "a number",
            float: "a number", type(None): "null"}.get(type(value), type(value).__name__)


def _short(value: object) -> str:
    text = json.dumps(value)
    return text if len(text) <= 40 else text[:37] + "..."


@dataclass
class RunInfo:
    """What ``run.json`` holds: everything needed to reproduce and interpret the run.

    Attributes:
        model: "ramvsnet" or "casmvsnet" (the config preset name) .
        weights: path of the weights file used.
        weights_sha256: its SHA-256.
        model_config: the full ModelConfig as a dict.
        theta: the fusion threshold applied to depth/ (docs/THETA.md).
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
        stage_memory_mb: the row-tile budget of ``--stage-memory-mb`` (MiB), or None (whole stages); tiles give the
            same depths, so this records how the run was computed, not what it means.
        upscale: the network ran on the images enlarged this many times (``--upscale``; 1: at ``size``); every
            map and volume is on the run's own grid either way.
        upscale_at: "all", or "edges": the maps are the enlarged forward's near the plain forward's depth edges
            and the plain forward's elsewhere (``--upscale-at``); older runs read as "all".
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
    stage_memory_mb: float | None = None
    upscale: int = 1
    upscale_at: str = "all"

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=2)

    @classmethod
    def from_json(cls, path: Path) -> RunInfo:
        """Reads and checks ``run.json``: every field present with its type, sizes and view ids in range.

        Raises:
            InputError: naming the file and the field: unreadable, not UTF-8 JSON, a field missing, unknown or of
                the wrong type or range.
        """
        try:
            data = json.loads(path.read_text(encoding="utf-8-sig"))
        except (OSError, ValueError) as error:  # ValueError: JSONDecodeError and UnicodeDecodeError
            raise InputError(path, "", f"cannot read run description ({error})") from None
        if not isinstance(data, dict):
            raise InputError(path, "", f"not a ramvsnet run description (a JSON {type(data).__name__}, not an "
                                       "object)")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise InputError(path, unknown[0], "unknown field; not a ramvsnet run description")
        required = [f.name for f in fields(cls) if f.default is MISSING and f.default_factory is MISSING]
        for name in required:
            if name not in data:
                raise InputError(path, name, "missing; not a ramvsnet run description")
        checked = dict(data)
        for name, kind in (("model", str), ("weights", str), ("weights_sha256", str), ("scene", str),
                           ("package_version", str), ("torch_version", str), ("device", str), ("precision", str),
                           ("model_config", dict), ("timings_s", dict), ("save_volumes", bool)):
            if name in data and not isinstance(data[name], kind):
                raise InputError(path, name, f"must be a JSON {_JSON_NAMES[kind]}, got {_json_type(data[name])}")
        for name in ("input_size", "size"):
            value = data[name]
            if not (isinstance(value, list) and len(value) == 2 and all(_is_int(n) for n in value)
                    and all(1 <= n <= MAX_RUN_SIDE for n in value)):
                raise InputError(path, name, f"must be [H, W], two integers in 1..{MAX_RUN_SIDE}, got "
                                             f"{_short(value)}")
            checked[name] = (int(value[0]), int(value[1]))
        views = data["view_ids"]
        if not (isinstance(views, list) and all(_is_int(v) and 0 <= v < 10**8 for v in views)):
            raise InputError(path, "view_ids", f"must be a list of view ids (integers 0..99999999), got "
                                               f"{_short(views)}")
        if len(set(views)) != len(views):
            raise InputError(path, "view_ids", "lists a view twice")
        budget = data.get("stage_memory_mb")
        if budget is not None:
            if not (isinstance(budget, (int, float)) and not isinstance(budget, bool) and math.isfinite(budget)
                    and budget > 0):
                raise InputError(path, "stage_memory_mb", f"must be a positive number of MiB or null, got "
                                                          f"{_short(budget)}")
            checked["stage_memory_mb"] = float(budget)
        checked["upscale"] = checked_upscale(data.get("upscale", 1), str(path), "upscale")
        checked["upscale_at"] = checked_upscale_at(data.get("upscale_at", "all"), str(path), "upscale_at")
        theta = data["theta"]
        if not (isinstance(theta, (int, float)) and not isinstance(theta, bool) and 0 < theta <= 1):
            raise InputError(path, "theta", f"must be a number in (0, 1], got {_short(theta)}")
        checked["theta"] = float(theta)
        if not (_is_int(data["num_views"]) and data["num_views"] >= 1):
            raise InputError(path, "num_views", f"must be an integer ≥ 1, got {_short(data['num_views'])}")
        return cls(**checked)


@dataclass(frozen=True)
class StageVolumes:
    """The cached volumes of one stage of one view.

    Attributes:
        prob: (D, H_s, W_s) softmax probabilities over hypotheses, or None where a reader asked for the others
            only (:func:`read_volumes` with ``probabilities=False``: ``mesh``, which never uses them).
        sdf: (D, H_s, W_s) predicted signed distance in (-1, 1), or None (casmvsnet, or read with
            ``distances=False``).
        hypotheses: (D, H_s, W_s) hypothesis depths, scene units.
    """

    prob: np.ndarray | None
    sdf: np.ndarray | None
    hypotheses: np.ndarray


def write_volumes(path: Path, stages: list[StageVolumes], dtype: np.dtype = np.float16) -> None:
    """Writes one view's per-stage volumes as ``prob_stage{s}``, ``sdf_stage{s}``, ``hypo_stage{s}`` (s from 1).

    Probabilities and distances are stored as ``dtype`` (float16 by default); hypotheses always as float32 since
    float16 cannot hold millimetre depths around 900 to better than 0.5 mm. Arrays already in those dtypes are
    written as they are (numpy's float32 → float16 cast runs at about 50 M values/s, so ``infer`` casts with
    torch before it calls this; both round to nearest even).
    """
    arrays: dict[str, np.ndarray] = {}
    for index, stage in enumerate(stages, start=1):
        arrays[f"prob_stage{index}"] = stage.prob.astype(dtype, copy=False)
        arrays[f"hypo_stage{index}"] = stage.hypotheses.astype(np.float32, copy=False)
        if stage.sdf is not None:
            arrays[f"sdf_stage{index}"] = stage.sdf.astype(dtype, copy=False)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as handle:
            np.savez(handle, **arrays)


def stage_sizes(size: tuple[int, int], num_stages: int) -> list[tuple[int, int]]:
    """(H_s, W_s) of each of ``num_stages`` stages of a run of ``size`` = (H, W), coarse to fine: stage s of S has
    stride 2^(S−s), its grid is ``ceil(H / stride) × ceil(W / stride)``, the last stage is at ``size``."""
    return [(math.ceil(size[0] / 2 ** (num_stages - s)), math.ceil(size[1] / 2 ** (num_stages - s)))
            for s in range(1, num_stages + 1)]


@dataclass(frozen=True)
class VolumesLayout:
    """What a volumes file declares, from its ``.npy`` headers alone (:func:`volumes_layout`).

    Attributes:
        stage_shapes: (D, H_s, W_s) of each stage, coarse to fine.
        has_sdf: every stage has a distance volume (False: none has).
    """

    stage_shapes: list[tuple[int, int, int]]
    has_sdf: bool


def _human_bytes(count: int) -> str:
    value = float(count)
    for unit in ("bytes", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if value < 1024 or unit == "PiB":
            return f"{value:.0f} {unit}" if unit == "bytes" else f"{value:.1f} {unit}"
        value /= 1024
    raise AssertionError("unreachable")


def _npy_header(path: Path, name: str, handle) -> tuple[tuple[int, ...], bool, np.dtype]:
    """(shape, fortran_order, dtype) of the ``.npy`` stream ``handle``, left at the first data byte (under
    :data:`_NPY_HEADER_LOCK`)."""
    with _NPY_HEADER_LOCK:
        version = np.lib.format.read_magic(handle)
        if version == (1, 0):
            return np.lib.format.read_array_header_1_0(handle)
        if version == (2, 0):
            return np.lib.format.read_array_header_2_0(handle)
    raise InputError(path, name, f"unsupported .npy format version {version[0]}.{version[1]}")


def _member_header(path: Path, archive: zipfile.ZipFile, member: zipfile.ZipInfo
                   ) -> tuple[tuple[int, ...], np.dtype]:
    """Shape and dtype of one ``.npy`` member from its header, checked against the member's uncompressed size."""
    name = member.filename.removesuffix(".npy")
    try:
        with archive.open(member) as handle:
            shape, _, dtype = _npy_header(path, name, handle)
            offset = handle.tell()
    except (ValueError, EOFError, OSError, NotImplementedError, zipfile.BadZipFile, zlib.error) as error:
        raise InputError(path, name, f"not a readable .npy array ({error})") from None
    if dtype.kind != "f" or dtype.itemsize not in _VOLUME_ITEMSIZES or dtype.hasobject:
        raise InputError(path, name, f"has dtype {dtype}; volumes are float16 or float32")
    if len(shape) != 3 or min(shape) < 1:
        raise InputError(path, name, f"has shape {shape}; volumes are (D, H, W) with every side ≥ 1")
    declared = math.prod(shape) * dtype.itemsize
    stored = member.file_size - offset
    if declared != stored:
        raise InputError(path, name, f"declares {shape} {dtype} ({_human_bytes(declared)}) but its member holds "
                                     f"{_human_bytes(max(stored, 0))} of data")
    return tuple(int(n) for n in shape), dtype


def _members(path: Path, archive: zipfile.ZipFile) -> dict[str, zipfile.ZipInfo]:
    """The volume members of the archive by array name (``prob_stage1``, ...); other members are ignored."""
    members = {}
    for member in archive.infolist():  # a repeated name: the last one wins, as ZipFile.open(name) would
        if _VOLUME_MEMBER.match(member.filename):
            members[member.filename.removesuffix(".npy")] = member
    return members


def _layout(path: Path, archive: zipfile.ZipFile, size: tuple[int, int] | None,
            num_hypotheses: tuple[int, ...] | None) -> tuple[VolumesLayout, dict[str, zipfile.ZipInfo]]:
    members = _members(path, archive)
    headers = {name: _member_header(path, archive, member) for name, member in members.items()}
    count = 0
    while f"prob_stage{count + 1}" in headers:
        count += 1
    if count == 0:
        raise InputError(path, "prob_stage1", "no volumes in this file")
    extra = sorted(n for n in headers if int(n.rsplit("stage", 1)[1]) > count)
    if extra:
        raise InputError(path, extra[0], f"belongs to no stage: the file's probability volumes are prob_stage1 to "
                                         f"prob_stage{count}")
    with_sdf = [s for s in range(1, count + 1) if f"sdf_stage{s}" in headers]
    if with_sdf and len(with_sdf) != count:
        missing = next(s for s in range(1, count + 1) if s not in with_sdf)
        raise InputError(path, f"sdf_stage{missing}", "missing, while other stages have a distance volume "
                                                      "(give every stage one, or none)")
    expected_sizes = stage_sizes(size, count) if size is not None else None
    if num_hypotheses is not None and len(num_hypotheses) != count:
        raise InputError(path, f"prob_stage{count}", f"the file has {count} stages, run.json's model_config "
                                                     f"has {len(num_hypotheses)} (num_hypotheses {num_hypotheses})")
    shapes = []
    for stage in range(1, count + 1):
        prob_name = f"prob_stage{stage}"
        shape = headers[prob_name][0]
        planes = shape[0]
        if num_hypotheses is not None and planes != num_hypotheses[stage - 1]:
            raise InputError(path, prob_name, f"has {planes} hypotheses, run.json's model_config says "
                                              f"{num_hypotheses[stage - 1]}")
        if planes > MAX_HYPOTHESES:
            raise InputError(path, prob_name, f"declares {planes} hypotheses, more than {MAX_HYPOTHESES}")
        if f"hypo_stage{stage}" not in headers:
            raise InputError(path, f"hypo_stage{stage}", "missing (the hypothesis depths of the stage)")
        for name in (f"hypo_stage{stage}", f"sdf_stage{stage}"):
            if name in headers and headers[name][0] != shape:
                raise InputError(path, name, f"has shape {headers[name][0]}, {prob_name} has {shape}")
        if expected_sizes is not None and shape[1:] != expected_sizes[stage - 1]:
            h, w = expected_sizes[stage - 1]
            raise InputError(path, prob_name, f"is {shape[1]}×{shape[2]} per plane; stage {stage} of {count} of "
                                              f"this {size[0]}×{size[1]} run must be {h}×{w}")
        shapes.append(shape)
    return VolumesLayout(stage_shapes=shapes, has_sdf=bool(with_sdf)), members


def _num_hypotheses(info: RunInfo) -> tuple[int, ...] | None:
    """The planes per stage run.json records (``model_config["num_hypotheses"]``), or None."""
    planes = info.model_config.get("num_hypotheses") if isinstance(info.model_config, dict) else None
    if isinstance(planes, (list, tuple)) and planes and all(isinstance(n, int) and n > 0 for n in planes):
        return tuple(planes)
    return None


def volumes_layout(path: Path, size: tuple[int, int] | None = None,
                   num_hypotheses: tuple[int, ...] | None = None) -> VolumesLayout:
    """Check a volumes file from its ``.npy`` headers without reading any array data.

    Args:
        path: a ``volumes/<id>.npz``.
        size: (H, W) of the run's depth maps (run.json ``size``): each stage must be on its grid
            (:func:`stage_sizes`). None skips that check.
        num_hypotheses: planes per stage the run used; None allows up to :data:`MAX_HYPOTHESES` per stage.

    Raises:
        InputError: naming the file and the array: not a zip, an unreadable or non-float member, a header whose
            declared size differs from the member's uncompressed size, arrays of one stage that disagree, a stage
            off the run's grid, missing stages or hypothesis arrays, distance volumes on some stages only.
    """
    with _checked_volumes(Path(path), size, num_hypotheses) as (_, layout, _):
        return layout


@contextmanager
def _checked_volumes(path: Path, size: tuple[int, int] | None, num_hypotheses: tuple[int, ...] | None,
                     ) -> Iterator[tuple[zipfile.ZipFile, VolumesLayout, dict[str, zipfile.ZipInfo]]]:
    """The open archive of a volumes file, its layout and members once every header passed :func:`_layout`'s
    checks; a file the zip reader cannot read, here or in the ``with`` body, is an :class:`InputError` naming it."""
    try:
        with zipfile.ZipFile(path) as archive:
            layout, members = _layout(path, archive, size, num_hypotheses)
            yield archive, layout, members
    except (OSError, zipfile.BadZipFile, zipfile.LargeZipFile, zlib.error) as error:
        raise InputError(path, "", f"cannot read volumes ({error})") from None


def _read_member(path: Path, archive: zipfile.ZipFile, member: zipfile.ZipInfo) -> np.ndarray:
    name = member.filename.removesuffix(".npy")
    try:
        with archive.open(member) as handle:
            shape, fortran_order, dtype = _npy_header(path, name, handle)
            if dtype.hasobject:
                raise ValueError(f"dtype {dtype} holds Python objects")
            flat = np.empty(math.prod(shape), dtype=dtype)
            read = handle.readinto(memoryview(flat).cast("B"))
            if read != flat.nbytes:
                raise EOFError(f"{read} of {flat.nbytes} data bytes")
            array = flat.reshape(shape, order="F" if fortran_order else "C")
    except (ValueError, EOFError, OSError, NotImplementedError, zipfile.BadZipFile, zlib.error) as error:
        raise InputError(path, name, f"cannot read the array ({error})") from None
    array = array.astype(np.float32, copy=False)
    if not np.isfinite(array).all():
        raise InputError(path, name, f"{int((~np.isfinite(array)).sum())} non-finite values")
    return array


def read_volumes(path: Path, last_only: bool = False, *, size: tuple[int, int] | None = None,
                 num_hypotheses: tuple[int, ...] | None = None, probabilities: bool = True,
                 distances: bool = True) -> list[StageVolumes]:
    """Reads what :func:`write_volumes` wrote, as float32 arrays; with ``last_only`` just the final stage (a
    one-element list; the npz members of the other stages are never decompressed). Without ``probabilities``
    (or ``distances``) those members are not decompressed either, and each stage's ``prob`` (``sdf``) is None:
    a reader that needs only the hypotheses and S holds a third less.

    Every member's header is checked first (:func:`volumes_layout`, with ``size`` and ``num_hypotheses``); only
    then is data read, each member at most its declared size.

    Raises:
        InputError: see :func:`volumes_layout`; also non-finite values, and corrupt compressed data.
    """
    path = Path(path)
    with _checked_volumes(path, size, num_hypotheses) as (archive, layout, members):
        count = len(layout.stage_shapes)
        return [StageVolumes(prob=(_read_member(path, archive, members[f"prob_stage{index}"]) if probabilities
                                   else None),
                             sdf=(_read_member(path, archive, members[f"sdf_stage{index}"])
                                  if layout.has_sdf and distances else None),
                             hypotheses=_read_member(path, archive, members[f"hypo_stage{index}"]))
                for index in range(count if last_only else 1, count + 1)]


def read_window(path: Path, stage: int, *, size: tuple[int, int] | None = None,
                num_hypotheses: tuple[int, ...] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The first and last hypothesis depths (d_0, d_{D−1}), each (H_s, W_s) float32, of ``stage`` (from 1) of a
    :func:`write_volumes` file: the stage's window, read from its hypotheses alone (no probability or distance is
    decompressed), after the checks of :func:`read_volumes`.

    Raises:
        InputError: see :func:`read_volumes`; also a stage the file does not hold.
    """
    path = Path(path)
    with _checked_volumes(path, size, num_hypotheses) as (archive, layout, members):
        if not 1 <= stage <= len(layout.stage_shapes):
            raise InputError(path, f"hypo_stage{stage}", f"no such stage (the file holds {len(layout.stage_shapes)})")
        hypotheses = _read_member(path, archive, members[f"hypo_stage{stage}"])
    return hypotheses[0].copy(), hypotheses[-1].copy()


def checked_map(path: Path, array: np.ndarray, size: tuple[int, int], kind: str) -> np.ndarray:
    """``array`` (read from the PFM ``path``) when it is one (H, W) channel of the run's ``size``.

    Raises:
        InputError: field ``channels`` for a colour PFM (``PF``, 3 channels), ``size`` for another (H, W) than
            run.json's, each naming ``path``.
    """
    if array.ndim != 2:
        raise InputError(path, "channels", f"has {array.shape[2]} channels (a colour PFM, 'PF'); a {kind} map has "
                                           "one ('Pf')")
    if array.shape != size:
        raise InputError(path, "size", f"is {array.shape[0]}×{array.shape[1]}, run.json says {size[0]}×{size[1]}")
    return array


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

    def kept_mass_path(self, view: int) -> Path:
        """``kept_mass/<id>.pfm``: the probability mass of the planes θ-fusion kept at the last stage (runs with
        distance volumes; < 1 % is where the paper's rule jumps to an improbable plane)."""
        return self.root / "kept_mass" / f"{view:08d}.pfm"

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

    def map_size(self) -> tuple[int, int]:
        """run.json's ``size`` (H, W) of the maps."""
        return tuple(self.info().size)

    def read_depth(self, view: int, *, size: tuple[int, int] | None = None) -> np.ndarray:
        """(H, W) float32 depth, scene units.

        Args:
            view: the view id.
            size: run.json's ``size``, when the caller has it (else read from run.json, see :meth:`map_size`).

        Raises:
            InputError: naming the file: missing, not a one-channel map of run.json's size, NaNs.
        """
        path = self.depth_path(view)
        if not path.is_file():
            raise InputError(path, "", "missing depth map; re-run `ramvsnet infer`")
        depth = self._read_map(path, "depth", size)
        if np.isnan(depth).any():
            raise InputError(path, "depth", f"{int(np.isnan(depth).sum())} NaN values")
        return depth

    def read_confidence(self, view: int, *, size: tuple[int, int] | None = None) -> np.ndarray:
        """(H, W) float32 photometric confidence (NaNs kept: callers decide); ``size`` as for :meth:`read_depth`.

        Raises:
            InputError: naming the file: missing, or not a one-channel map of run.json's size.
        """
        path = self.confidence_path(view)
        if not path.is_file():
            raise InputError(path, "", "missing confidence map; re-run `ramvsnet infer`")
        return self._read_map(path, "confidence", size)

    def _read_map(self, path: Path, kind: str, size: tuple[int, int] | None) -> np.ndarray:
        """The PFM at ``path``, checked to be one channel of run.json's size (``size``, or :meth:`map_size`)."""
        return checked_map(path, read_pfm(path), tuple(size) if size is not None else self.map_size(), kind)

    def read_cam(self, view: int) -> CamFile:
        return read_cam_file(self.cam_path(view))

    def read_volumes(self, view: int, last_only: bool = False, *, probabilities: bool = True,
                     distances: bool = True) -> list[StageVolumes]:
        """All stages of the view's cached volumes (or only the last, and only the members asked for, see
        :func:`read_volumes`), checked against run.json's size and planes per stage before any data is read."""
        path = self._existing_volumes(view)
        info = self.info()
        return read_volumes(path, last_only=last_only, size=tuple(info.size), num_hypotheses=_num_hypotheses(info),
                            probabilities=probabilities, distances=distances)

    def read_window(self, view: int, stage: int) -> tuple[np.ndarray, np.ndarray]:
        """:func:`read_window` of the view's cached volumes, checked against run.json like :meth:`read_volumes`."""
        path = self._existing_volumes(view)
        info = self.info()
        return read_window(path, stage, size=tuple(info.size), num_hypotheses=_num_hypotheses(info))

    def volumes_layout(self, view: int) -> VolumesLayout:
        """Stage shapes and distance presence of the view's volumes from their headers alone, checked like
        :meth:`read_volumes` (cheap: for validating every view before a long command)."""
        path = self._existing_volumes(view)
        info = self.info()
        return volumes_layout(path, size=tuple(info.size), num_hypotheses=_num_hypotheses(info))

    def _existing_volumes(self, view: int) -> Path:
        path = self.volumes_path(view)
        if not path.is_file():
            raise InputError(path, "", "no cached volumes; re-run `ramvsnet infer --save-volumes`")
        return path
