"""Hostile ``volumes/*.npz`` files: arrays that disagree, a header declaring 227 TiB, a member inflating to 1 GiB.

Each is one line and exit status 2 from ``fuse --theta``, ``eval --theta``, ``record`` and ``view``, decided from
the ``.npy`` headers before any array data is read (so the tests take milliseconds and no memory). The zip files
are written by hand: the 1 GiB member is a deflate stream of repeated fully-flushed blocks of zeros (4.7 MB on
disk, built in a fraction of a second) that nothing here ever inflates.
"""

from __future__ import annotations

import functools
import io
import shutil
import socket
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest

from ramvsnet.cli import main
from ramvsnet.errors import InputError
from ramvsnet.inference.run_folder import RunFolder, read_volumes, read_window, volumes_layout
from ramvsnet.pointcloud.ply import write_points
from tests.workbench.test_viewer_state import make_run

STAGE_SHAPES = [(8, 12, 16), (4, 24, 32), (4, 48, 64)]  # make_run: 48×64, 8/4/4 planes
HOSTILE_VIEW = 1
_CHUNK = 1 << 22  # 4 MiB of zeros per deflate block


@pytest.fixture(scope="module")
def base_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real tiny run (``ramvsnet infer --save-volumes`` of the 3-view plane scene), with GT points for eval."""
    run = make_run(tmp_path_factory.mktemp("volumes"))
    info = RunFolder.open(run).info()
    cam = RunFolder.open(run).read_cam(0)
    v, u = np.meshgrid(np.arange(0, 48, 2.0), np.arange(0, 64, 2.0), indexing="ij")
    rays = np.linalg.inv(cam.intrinsic) @ np.stack([u.ravel(), v.ravel(), np.ones(u.size)])
    write_points(Path(info.scene) / "gt" / "points.ply", (rays * 600.0).T)  # the plane z = 600 in view 0's frame
    return run


def _npy(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.lib.format.write_array(buffer, array, allow_pickle=False)
    return buffer.getvalue()


def _npy_header(shape: tuple[int, ...], descr: str) -> bytes:
    buffer = io.BytesIO()
    np.lib.format.write_array_header_1_0(buffer, {"descr": descr, "fortran_order": False, "shape": shape})
    return buffer.getvalue()


@functools.lru_cache(maxsize=4)
def _zeros_member(header: bytes, chunks: int) -> tuple[bytes, int, int]:
    """(raw deflate stream, CRC-32, uncompressed size) of ``header`` followed by ``chunks`` × 4 MiB of zeros."""
    compressor = zlib.compressobj(1, zlib.DEFLATED, -15)
    head = compressor.compress(header) + compressor.flush(zlib.Z_FULL_FLUSH)
    compressor = zlib.compressobj(1, zlib.DEFLATED, -15)
    zeros = bytes(_CHUNK)
    block = compressor.compress(zeros) + compressor.flush(zlib.Z_FULL_FLUSH)  # no reference back: repeatable
    final = zlib.compressobj(1, zlib.DEFLATED, -15).flush(zlib.Z_FINISH)
    crc = zlib.crc32(header)
    for _ in range(chunks):
        crc = zlib.crc32(zeros, crc)
    return head + block * chunks + final, crc, len(header) + chunks * _CHUNK


def _write_zip(path: Path, members: dict[str, bytes | tuple[bytes, int, int]]) -> None:
    """A zip of ``name.npy`` members: bytes are stored; (deflate stream, crc, size) are written as deflated."""
    out, directory = bytearray(), bytearray()
    for name, member in members.items():
        filename = f"{name}.npy".encode()
        if isinstance(member, bytes):
            method, data, crc, size = 0, member, zlib.crc32(member), len(member)
        else:
            method, (data, crc, size) = 8, member
        offset = len(out)
        out += struct.pack("<IHHHHHIIIHH", 0x04034B50, 20, 0, method, 0, 0x21, crc, len(data), size,
                           len(filename), 0) + filename + data
        directory += struct.pack("<IHHHHHHIIIHHHHHII", 0x02014B50, 20, 20, 0, method, 0, 0x21, crc, len(data), size,
                                 len(filename), 0, 0, 0, 0, 0, offset) + filename
    end = struct.pack("<IHHHHIIH", 0x06054B50, 0, 0, len(members), len(members), len(directory), len(out), 0)
    path.write_bytes(bytes(out + directory + end))


def _valid_members(run: Path) -> dict[str, bytes]:
    with np.load(run / "volumes" / f"{HOSTILE_VIEW:08d}.npz") as data:
        return {name: _npy(data[name]) for name in data.files}


def _hostile(kind: str, run: Path) -> tuple[dict, tuple[str, ...]]:
    """The members of a hostile file of ``kind``, and words its one-line error must contain."""
    members: dict = _valid_members(run)
    if kind == "disagree":
        with np.load(run / "volumes" / f"{HOSTILE_VIEW:08d}.npz") as data:
            members["hypo_stage3"] = _npy(data["hypo_stage3"][:, :, :60])
        return members, ("hypo_stage3", "(4, 48, 60)", "(4, 48, 64)")
    if kind == "huge-header":  # 227 TiB declared, 16 bytes stored
        members["prob_stage1"] = _npy_header((227, 1 << 20, 1 << 18), "<f4") + bytes(16)
        return members, ("prob_stage1", "227.0 TiB", "16 bytes")
    if kind == "inflates-1GiB":  # a correct header, then 1 GiB of zeros in the member
        members["prob_stage1"] = _zeros_member(_npy_header(STAGE_SHAPES[0], "<f2"), 256)
        return members, ("prob_stage1", "3.0 KiB", "1.0 GiB")
    if kind == "planes-1GiB":  # a truthful header of 2.8 million planes: 1020 MiB of data
        planes = 255 * _CHUNK // (12 * 16 * 2)
        members["prob_stage1"] = _zeros_member(_npy_header((planes, 12, 16), "<f2"), 255)
        return members, ("prob_stage1", f"{planes} hypotheses", "says 8")
    raise ValueError(kind)


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


COMMANDS = {
    "fuse": lambda run, tmp: ["fuse", str(run), "--theta", "0.5", "--quiet"],
    "eval": lambda run, tmp: ["eval", str(run), "--theta", "0.5,1.0"],
    "record": lambda run, tmp: ["record", str(run), "--out", str(tmp / "run.rrd")],
    "view": lambda run, tmp: ["view", str(run), "--port", str(_free_port())],
}
KINDS = ("disagree", "huge-header", "inflates-1GiB", "planes-1GiB")


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_hostile_volumes_are_one_line_and_exit_2(base_run: Path, tmp_path: Path, command: str, kind: str,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    run = tmp_path / "run"
    shutil.copytree(base_run, run)
    members, words = _hostile(kind, base_run)
    target = run / "volumes" / f"{HOSTILE_VIEW:08d}.npz"
    _write_zip(target, members)
    capsys.readouterr()
    assert main(COMMANDS[command](run, tmp_path)) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    for word in (str(target), *words):
        assert word in err, err
    assert not (tmp_path / "run.rrd").exists()


def test_layout_and_last_stage_read(base_run: Path) -> None:
    path = base_run / "volumes" / f"{HOSTILE_VIEW:08d}.npz"
    layout = volumes_layout(path, size=(48, 64), num_hypotheses=(8, 4, 4))
    assert layout.stage_shapes == STAGE_SHAPES and layout.has_sdf
    assert RunFolder.open(base_run).volumes_layout(HOSTILE_VIEW) == layout
    full = read_volumes(path, size=(48, 64))
    last = read_volumes(path, last_only=True, size=(48, 64))
    assert len(full) == 3 and len(last) == 1
    np.testing.assert_array_equal(last[0].prob, full[-1].prob)
    np.testing.assert_array_equal(last[0].sdf, full[-1].sdf)
    hypotheses_only = read_volumes(path, last_only=True, size=(48, 64), probabilities=False, distances=False)
    assert hypotheses_only[0].prob is None and hypotheses_only[0].sdf is None
    np.testing.assert_array_equal(hypotheses_only[0].hypotheses, full[-1].hypotheses)
    no_prob = RunFolder.open(base_run).read_volumes(HOSTILE_VIEW, probabilities=False)
    assert all(stage.prob is None for stage in no_prob)
    for stage, whole in zip(no_prob, full, strict=True):
        np.testing.assert_array_equal(stage.sdf, whole.sdf)


def test_npy_headers_are_parsed_under_the_lock_and_arrays_read_as_numpy_would(base_run: Path,
                                                                              monkeypatch: pytest.MonkeyPatch) -> None:
    """numpy parses .npy headers with ast, which CPython 3.11 < 3.11.8 cannot run in two threads at once
    (python/cpython#106905): every header parse of a volume read holds the module's lock; the arrays read
    outside it equal numpy's own reading, and reads from eight threads agree."""
    from concurrent.futures import ThreadPoolExecutor

    from ramvsnet.inference import run_folder

    path = base_run / "volumes" / f"{HOSTILE_VIEW:08d}.npz"
    real = np.lib.format.read_array_header_1_0
    parsed = []

    def checked(handle, *args, **kwargs):
        assert run_folder._NPY_HEADER_LOCK.locked()
        parsed.append(1)
        return real(handle, *args, **kwargs)

    monkeypatch.setattr(np.lib.format, "read_array_header_1_0", checked)
    stages = read_volumes(path, size=(48, 64))
    assert len(parsed) >= 2 * 9  # every member's header, once to check the layout and once to read it
    with np.load(path) as members:
        for index, stage in enumerate(stages, start=1):
            np.testing.assert_array_equal(stage.prob, members[f"prob_stage{index}"].astype(np.float32))
            np.testing.assert_array_equal(stage.hypotheses, members[f"hypo_stage{index}"])
    monkeypatch.setattr(np.lib.format, "read_array_header_1_0", real)
    with ThreadPoolExecutor(8) as pool:
        reads = list(pool.map(lambda _: read_volumes(path, size=(48, 64)), range(32)))
    for again in reads:
        for a, b in zip(again, stages):
            np.testing.assert_array_equal(a.sdf, b.sdf)


def test_window_read_from_the_hypotheses_alone(base_run: Path) -> None:
    path = base_run / "volumes" / f"{HOSTILE_VIEW:08d}.npz"
    full = read_volumes(path, size=(48, 64))
    for stage, volumes in enumerate(full, start=1):
        low, high = RunFolder.open(base_run).read_window(HOSTILE_VIEW, stage)
        np.testing.assert_array_equal(low, volumes.hypotheses[0])
        np.testing.assert_array_equal(high, volumes.hypotheses[-1])
        assert low.shape == STAGE_SHAPES[stage - 1][1:]
    with pytest.raises(InputError, match="hypo_stage4.*holds 3"):
        read_window(path, 4)


def test_stage_off_the_run_grid_and_non_float_arrays_are_refused(base_run: Path, tmp_path: Path) -> None:
    members = _valid_members(base_run)
    path = tmp_path / "v.npz"
    _write_zip(path, members)
    with pytest.raises(InputError, match=r"prob_stage1: is 12×16 per plane; stage 1 of 3 of this 48×50 run must be "
                                         r"12×13"):
        volumes_layout(path, size=(48, 50))
    _write_zip(path, {**members, "sdf_stage2": _npy(np.zeros((4, 24, 32), dtype=np.int32))})
    with pytest.raises(InputError, match="sdf_stage2: has dtype int32"):
        volumes_layout(path)
    del members["sdf_stage3"]
    _write_zip(path, members)
    with pytest.raises(InputError, match="sdf_stage3: missing"):
        volumes_layout(path)
