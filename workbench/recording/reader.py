"""Reading .rrd files back: a readable-recording check (for replay) and a summary of what a file holds (tests).

Built on ``rerun.chunk.RrdReader`` (the SDK's chunk reader; ``rr.dataframe`` is gone since 0.2x).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ramvsnet.errors import InputError

__all__ = ["OLDEST_READABLE", "EntityContents", "RecordingContents", "RecordingHeader", "TensorRecord",
           "check_recording", "read_component", "read_contents", "read_header", "read_tensors"]


@dataclass
class EntityContents:
    """What one entity path holds across the file.

    Attributes:
        components: component column names, e.g. ``"Tensor:data"``, ``"Pinhole:image_from_camera"``.
        timelines: the timelines its temporal rows are on (``"stage"``, ``"view"``, ``"step"``, ``"log_time"``).
        times: timeline → the sorted distinct times (sequence timelines only).
        rows: number of rows (log calls), static ones included.
        static: whether any row is static.
    """

    components: set[str] = field(default_factory=set)
    timelines: set[str] = field(default_factory=set)
    times: dict[str, list[int]] = field(default_factory=dict)
    rows: int = 0
    static: bool = False


@dataclass
class RecordingContents:
    """application_id and entity path (without the leading ``/``) → :class:`EntityContents` of the first recording
    in a file; ``blueprint_entities`` lists the blueprint store's entity paths (empty: no blueprint saved)."""

    application_id: str
    entities: dict[str, EntityContents]
    blueprint_entities: list[str]


#: rerun-sdk 0.41 reads .rrd files from Rerun 0.23 on (older ones: "incompatible with the local Rerun version";
#: measured with the bundled ``rerun`` binary on headers of 0.21–0.42). Newer files only get a Rerun warning and may
#: not load: refused here.
OLDEST_READABLE = (0, 23)

_MAGIC = b"RRF2"  # the .rrd stream header: magic, then the writer's version (major, minor, patch, meta), options
_LEGACY_MAGICS = (b"RRF0", b"RRF1", b"RRIS")


@dataclass(frozen=True)
class RecordingHeader:
    """What the first 12 bytes of an .rrd say: the writing Rerun version, as (major, minor, patch)."""

    version: tuple[int, int, int]

    @property
    def version_text(self) -> str:
        return ".".join(str(n) for n in self.version)


def read_header(path: str | Path) -> RecordingHeader:
    """The stream header of ``path``.

    Raises:
        InputError: one line: the file is missing, too short, not a Rerun file, or in an encoding older than this
            SDK reads (naming the file and both versions where the header has one).
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "", "no such recording file")
    with path.open("rb") as stream:
        head = stream.read(12)
    if len(head) < 12 or head[:4] not in (_MAGIC, *_LEGACY_MAGICS):
        raise InputError(path, "", "not a Rerun recording (no .rrd header); write one with `ramvsnet record`")
    version = (head[4], head[5], head[6])
    header = RecordingHeader(version)
    if head[:4] != _MAGIC or version[:2] < OLDEST_READABLE:
        raise InputError(path, "", f"written by Rerun {header.version_text}; this rerun-sdk {_sdk_version()} reads "
                                   f"recordings from {OLDEST_READABLE[0]}.{OLDEST_READABLE[1]} on: re-record it "
                                   f"with `ramvsnet record`")
    if version[:2] > _sdk_version_tuple()[:2]:
        raise InputError(path, "", f"written by Rerun {header.version_text}, newer than this rerun-sdk "
                                   f"{_sdk_version()}: upgrade rerun-sdk or re-record it with `ramvsnet record`")
    return header


def check_recording(path: str | Path):
    """Check ``path`` is a whole recording this SDK can read (header, then every frame); returns the RrdReader.

    Raises:
        InputError: one line, and no Rerun warning before it: the file is missing, not a Rerun file, written by
            an incompatible Rerun version (both versions named), truncated or damaged, or holds no recording.
    """
    import warnings

    from rerun.chunk import RrdReader

    path = Path(path)
    header = read_header(path)
    try:
        with warnings.catch_warnings():
            # A file without its footer (cut off while written, or streamed by `rerun --save`) gets a Rerun warning
            # about a "legacy format" before any error: the line below says what is wrong instead.
            warnings.simplefilter("ignore")
            reader = RrdReader(path)
            recordings = reader.recordings()
    except (RuntimeError, ValueError, OSError) as error:
        first_line = str(error).splitlines()[0] if str(error) else type(error).__name__
        what = ("truncated or damaged" if "exceeds file size" in first_line or "unexpected end" in
                first_line.lower() else "unreadable")
        versions = ("" if header.version[:2] == _sdk_version_tuple()[:2] else
                    f"written by Rerun {header.version_text}, read with rerun-sdk {_sdk_version()}: ")
        raise InputError(path, "", f"{what} Rerun recording ({versions}{_short(first_line)}); write it again with "
                                   "`ramvsnet record`") from None
    if not recordings:
        raise InputError(path, "", "a Rerun file without a recording (only a blueprint?)")
    return reader


def _short(message: str) -> str:
    """Rerun's error without the path it repeats."""
    return message.split(": ", 1)[1] if message.startswith("Failed to read RRD file at") else message


def _sdk_version_tuple() -> tuple[int, ...]:
    return tuple(int(part) for part in _sdk_version().split(".")[:3] if part.isdigit())


def _sdk_version() -> str:
    import rerun

    return rerun.__version__


def _chunks(reader, store=None) -> Iterator:
    return iter(reader.stream(store=store).to_chunks())


def read_contents(path: str | Path) -> RecordingContents:
    """Summarise the first recording of ``path`` (see :class:`RecordingContents`)."""
    reader = check_recording(path)
    entry = reader.recordings()[0]
    entities: dict[str, EntityContents] = {}
    for chunk in _chunks(reader, entry):
        name = chunk.entity_path.lstrip("/")
        contents = entities.setdefault(name, EntityContents())
        batch = chunk.to_record_batch()
        timelines = set(chunk.timeline_names)
        contents.rows += chunk.num_rows
        contents.static |= chunk.is_static
        contents.timelines |= timelines
        for column in batch.schema:
            kind = (column.metadata or {}).get(b"rerun:kind", b"").decode()
            if kind == "data" or (kind == "" and ":" in column.name):
                contents.components.add(column.name)
        for timeline in timelines:
            if timeline == "log_time" or timeline not in batch.schema.names:
                continue
            values = set(contents.times.get(timeline, [])) | set(batch.column(timeline).to_pylist())
            contents.times[timeline] = sorted(v for v in values if v is not None)
    blueprints = reader.blueprints()
    blueprint_entities = [c.entity_path for c in _chunks(reader, blueprints[0])] if blueprints else []
    return RecordingContents(application_id=entry.application_id, entities=entities,
                             blueprint_entities=blueprint_entities)


@dataclass(frozen=True)
class TensorRecord:
    """One logged ``Tensor``: shape, dim names, element type (``"F16"``, ``"F32"``, ...) and, if asked, the values."""

    shape: tuple[int, ...]
    dim_names: tuple[str, ...]
    dtype: str
    values: np.ndarray | None = None


_NUMPY_DTYPES = {"U8": np.uint8, "U16": np.uint16, "U32": np.uint32, "U64": np.uint64, "I8": np.int8,
                 "I16": np.int16, "I32": np.int32, "I64": np.int64, "F16": np.float16, "F32": np.float32,
                 "F64": np.float64}


def read_tensors(path: str | Path, entity: str, timeline: str = "stage", values: bool = False
                 ) -> dict[int, TensorRecord]:
    """The ``Tensor`` logged at ``entity`` at each time of ``timeline`` (time → :class:`TensorRecord`).

    Values are decoded only with ``values=True`` (slow for large tensors: meant for tests on tiny ones).
    """
    reader = check_recording(path)
    found: dict[int, TensorRecord] = {}
    for chunk in _chunks(reader, reader.recordings()[0]):
        if chunk.entity_path.lstrip("/") != entity.lstrip("/"):
            continue
        batch = chunk.to_record_batch()
        if "Tensor:data" not in batch.schema.names:
            continue
        column = batch.column("Tensor:data")  # list<struct<shape, names, buffer>>
        rows = column.value_parent_indices().to_pylist()
        tensors = column.flatten()
        shapes = tensors.field("shape").to_pylist()
        names = tensors.field("names").to_pylist()
        buffers = tensors.field("buffer")  # dense union, one child per element type
        kinds = [buffers.type.field(buffers.type.type_codes.index(code)).name
                 for code in buffers.type_codes.to_pylist()]
        times = batch.column(timeline).to_pylist()
        for index, row in enumerate(rows):
            array = None
            if values:
                array = np.asarray(buffers[index].as_py(), dtype=_NUMPY_DTYPES[kinds[index]]).reshape(shapes[index])
            found[int(times[row])] = TensorRecord(shape=tuple(int(n) for n in shapes[index]),
                                                  dim_names=tuple(names[index] or ()), dtype=kinds[index],
                                                  values=array)
    return found


def read_component(path: str | Path, entity: str, component: str, timeline: str | None = None
                   ) -> dict[int | None, list]:
    """The values of one component column (e.g. ``"Transform3D:translation"``) at ``entity``.

    Returns:
        time on ``timeline`` (None for static rows or without a timeline) → the row's list of instances, as
        Python objects (``pyarrow``'s ``as_py``).
    """
    reader = check_recording(path)
    found: dict[int | None, list] = {}
    for chunk in _chunks(reader, reader.recordings()[0]):
        if chunk.entity_path.lstrip("/") != entity.lstrip("/"):
            continue
        batch = chunk.to_record_batch()
        if component not in batch.schema.names:
            continue
        times = (batch.column(timeline).to_pylist() if timeline and timeline in batch.schema.names
                 else [None] * batch.num_rows)
        for time_value, cell in zip(times, batch.column(component).to_pylist()):
            if cell is not None:
                found[time_value] = cell
    return found
