"""Property-based fuzzing of the other parsers (image header and image, npz volumes, safetensors header, run.json):
random bytes and random mutations of valid files give either a valid result or :class:`InputError` naming the file
in one line, never another exception, and never more memory than the file's size (or, for volumes, run.json's size)
justifies. Peak memory is measured with tracemalloc (numpy arrays and Python buffers are traced). ~40 examples per
test, seconds in all. The mutation strategy is the one of ``test_fuzz_parsers.py``.
"""

from __future__ import annotations

import io
import json
import math
import tempfile
import tracemalloc
import zipfile
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from safetensors.torch import save as save_safetensors

from ramvsnet.errors import InputError
from ramvsnet.inference.run_folder import RunInfo, StageVolumes, read_volumes, stage_sizes, volumes_layout
from ramvsnet.io.images import MAX_PIXELS_PER_BYTE, read_image, read_image_size
from ramvsnet.models.weights import FORMAT, FORMAT_VERSION, read_card, read_config, read_tensors
from tests.io.test_fuzz_parsers import mutated

FUZZ = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                        HealthCheck.too_slow])
SLACK = 4 << 20  # bytes of bookkeeping any parser may use (interpreter, zipfile, json, safetensors objects)


def _png(width: int = 12, height: int = 8) -> bytes:
    image = (np.arange(height * width * 3, dtype=np.uint8).reshape(height, width, 3) * 7) % 251
    return cv2.imencode(".png", image)[1].tobytes()


def _jpeg(width: int = 16, height: int = 16) -> bytes:
    image = (np.arange(height * width * 3, dtype=np.uint8).reshape(height, width, 3) * 5) % 241
    return cv2.imencode(".jpg", image)[1].tobytes()


VALID_PNG = _png()
VALID_JPEG = _jpeg()

RUN_SIZE = (8, 12)
RUN_PLANES = (4, 3, 2)


def _volumes(compressed: bool) -> bytes:
    arrays = {}
    for index, ((h, w), planes) in enumerate(zip(stage_sizes(RUN_SIZE, 3), RUN_PLANES), start=1):
        arrays[f"prob_stage{index}"] = np.full((planes, h, w), 1.0 / planes, np.float16)
        arrays[f"sdf_stage{index}"] = np.zeros((planes, h, w), np.float16)
        arrays[f"hypo_stage{index}"] = np.linspace(500, 900, planes * h * w, dtype=np.float32).reshape(planes, h, w)
    buffer = io.BytesIO()
    (np.savez_compressed if compressed else np.savez)(buffer, **arrays)
    return buffer.getvalue()


VALID_NPZ = _volumes(compressed=False)
VALID_NPZ_COMPRESSED = _volumes(compressed=True)
#: what the largest valid volumes of this run need: every stage's three arrays as float32
RUN_VOLUME_BYTES = sum(3 * 4 * p * h * w for (h, w), p in zip(stage_sizes(RUN_SIZE, 3), RUN_PLANES))

VALID_SAFETENSORS = save_safetensors({"a.weight": torch.arange(6, dtype=torch.float32).reshape(2, 3),
                                      "b.bias": torch.ones(3)},
                                     metadata={"format": FORMAT, "format_version": FORMAT_VERSION,
                                               "config": "{}", "card": json.dumps({"steps": 3})})

VALID_RUN_JSON = json.dumps({
    "model": "ramvsnet", "weights": "w.safetensors", "weights_sha256": "0" * 64,
    "model_config": {"num_hypotheses": [4, 3, 2], "theta": 1.0}, "theta": 1.0, "num_views": 3, "scene": "/s",
    "input_size": [8, 12], "size": [8, 12], "view_ids": [0, 1, 2], "timings_s": {"total_s": 1.5},
    "package_version": "0.1", "torch_version": "2", "device": "cpu", "precision": "fp32", "save_volumes": True,
    "stage_memory_mb": 256.0, "upscale": 2, "upscale_at": "edges",
}, indent=2).encode()

# tokens that break binary and JSON files in interesting ways
BINARY_TOKENS = [b"\x00", b"\xff", b"\xff\xff\xff\xff", b"\x7f\xff\xff\xff", b"PK\x03\x04", b"PK\x01\x02", b"IHDR",
                 b"IEND", b"\xff\xd8", b"\xff\xc0", b"\xff\xda", b"\x93NUMPY", b"{", b"}", b"[", b"]", b"\"", b",",
                 b"null", b"true", b"-1", b"1e999", b"NaN", b"\"shape\": [99999, 99999, 99999]",
                 b"'shape': (100000000, 100000, 1000), ", b"\"data_offsets\": [0, 99999999999]", b"\xef\xbb\xbf"]


@st.composite
def mutated_binary(draw: st.DrawFn, valid: bytes) -> bytes:
    """``valid`` with random edits (:func:`mutated`), or with a token from :data:`BINARY_TOKENS` written over it."""
    data = bytearray(draw(mutated(valid)))
    if draw(st.booleans()):
        token = draw(st.sampled_from(BINARY_TOKENS))
        at = draw(st.integers(0, max(0, len(data) - 1)))
        data[at:at + len(token)] = token
    return bytes(data)


def _parse(reader: Callable[[Path], object], data: bytes, name: str, budget: int) -> object | None:
    """The parser's result for a file holding ``data``, or None when it refused it with InputError; fails when the
    parse allocated more than ``budget`` bytes at its peak (plus :data:`SLACK`)."""
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / name
        path.write_bytes(data)
        tracemalloc.start()
        try:
            result = reader(path)
        except InputError as error:
            assert error.source == str(path)  # names the file
            assert "\n" not in str(error)  # one line
            result = None
        finally:
            peak = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
        assert peak <= budget + SLACK, f"{peak} bytes at the peak for a {len(data)}-byte file"
        return result


# image header and image ----------------------------------------------------------------------------------------

def _check_image(data: bytes, suffix: str) -> None:
    decoded_budget = 3 * MAX_PIXELS_PER_BYTE * len(data) + 2 * len(data)
    size = _parse(read_image_size, data, f"00000000{suffix}", decoded_budget)
    if size is not None:
        height, width = size
        assert isinstance(height, int) and isinstance(width, int) and height > 0 and width > 0
        assert height * width <= MAX_PIXELS_PER_BYTE * len(data)
    image = _parse(read_image, data, f"00000000{suffix}", decoded_budget)
    if image is not None:
        assert image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3
        assert image.shape[0] * image.shape[1] <= MAX_PIXELS_PER_BYTE * len(data)


def test_valid_images_parse() -> None:
    assert _parse(read_image_size, VALID_PNG, "a.png", 1 << 20) == (8, 12)
    assert _parse(read_image_size, VALID_JPEG, "a.jpg", 1 << 20) == (16, 16)
    assert _parse(read_image, VALID_PNG, "a.png", 1 << 20).shape == (8, 12, 3)


@pytest.mark.parametrize("width, height", [(1 << 16, 1 << 16), (0x7FFFFFFF, 0x7FFFFFFF), (40000, 30000)])
def test_png_header_declaring_more_than_the_file_holds(tmp_path: Path, width: int, height: int) -> None:
    """A tiny PNG whose IHDR declares gigapixels is refused from the header, before the decoder allocates it."""
    import struct
    import zlib

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    chunk = struct.pack(">I", len(ihdr)) + b"IHDR" + ihdr + struct.pack(">I", zlib.crc32(b"IHDR" + ihdr))
    data = VALID_PNG[:8] + chunk + VALID_PNG[33:]
    for reader in (read_image_size, read_image):
        with pytest.raises(InputError, match="declares .* pixels, more than a file of"):
            _parse_strict(reader, tmp_path / "00000000.png", data)


def _parse_strict(reader: Callable[[Path], object], path: Path, data: bytes) -> object:
    path.write_bytes(data)
    return reader(path)


@FUZZ
@given(data=st.binary(max_size=512))
def test_random_bytes_as_images(data: bytes) -> None:
    _check_image(data, ".png")


@FUZZ
@given(data=mutated_binary(VALID_PNG))
def test_mutated_png_files(data: bytes) -> None:
    _check_image(data, ".png")


@FUZZ
@given(data=mutated_binary(VALID_JPEG))
def test_mutated_jpeg_files(data: bytes) -> None:
    _check_image(data, ".jpg")


# npz volumes ---------------------------------------------------------------------------------------------------

def _check_volumes(data: bytes) -> None:
    budget = 2 * (len(data) + RUN_VOLUME_BYTES)

    def layout(path: Path) -> object:
        return volumes_layout(path, size=RUN_SIZE, num_hypotheses=RUN_PLANES)

    def read(path: Path) -> object:
        return read_volumes(path, size=RUN_SIZE, num_hypotheses=RUN_PLANES)

    shapes = _parse(layout, data, "00000000.npz", budget)
    stages = _parse(read, data, "00000000.npz", budget)
    if stages is not None:
        assert shapes is not None and [s.prob.shape for s in stages] == shapes.stage_shapes
        for stage, planes, (h, w) in zip(stages, RUN_PLANES, stage_sizes(RUN_SIZE, 3)):
            assert isinstance(stage, StageVolumes)
            for array in (stage.prob, stage.hypotheses) + ((stage.sdf,) if stage.sdf is not None else ()):
                assert array.dtype == np.float32 and array.shape == (planes, h, w)
                assert np.isfinite(array).all()


def test_valid_volumes_parse() -> None:
    for data in (VALID_NPZ, VALID_NPZ_COMPRESSED):
        assert len(_parse(lambda p: read_volumes(p, size=RUN_SIZE, num_hypotheses=RUN_PLANES), data,
                          "00000000.npz", 1 << 22)) == 3


@FUZZ
@given(data=st.binary(max_size=512))
def test_random_bytes_as_volumes(data: bytes) -> None:
    _check_volumes(data)


@FUZZ
@given(data=mutated_binary(VALID_NPZ))
def test_mutated_volumes(data: bytes) -> None:
    _check_volumes(data)


@FUZZ
@given(data=mutated_binary(VALID_NPZ_COMPRESSED))
def test_mutated_compressed_volumes(data: bytes) -> None:
    _check_volumes(data)


def _compressed_spans(data: bytes) -> list[tuple[int, int]]:
    """(start, end) of each member's compressed bytes in the zip ``data``."""
    with zipfile.ZipFile(io.BytesIO(data)) as archive:
        spans = []
        for member in archive.infolist():
            start = member.header_offset + 30 + len(member.filename.encode()) + len(member.extra)
            spans.append((start, start + member.compress_size))
        return spans


@FUZZ
@given(data=st.data())
def test_corrupt_deflate_streams(data: st.DataObject) -> None:
    """Bytes flipped inside a member's deflate stream (zlib errors, CRC errors, or data that still inflates)."""
    spans = _compressed_spans(VALID_NPZ_COMPRESSED)
    start, end = data.draw(st.sampled_from(spans))
    corrupt = bytearray(VALID_NPZ_COMPRESSED)
    for _ in range(data.draw(st.integers(1, 3))):
        at = data.draw(st.integers(start, end - 1))
        corrupt[at] = data.draw(st.integers(0, 255))
    _check_volumes(bytes(corrupt))


def test_compressed_member_inflating_beyond_the_run_is_refused_before_inflating(tmp_path: Path) -> None:
    """A deflated member of a few KiB that declares (and inflates to) 64 MiB: refused from the header alone."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
        big = io.BytesIO()
        np.save(big, np.zeros((4, 2048, 2048), np.float32))
        archive.writestr("prob_stage1.npy", big.getvalue())
    data = buffer.getvalue()
    assert len(data) < 1 << 20
    with pytest.raises(InputError, match="prob_stage1"):
        _parse_strict(lambda p: read_volumes(p, size=RUN_SIZE, num_hypotheses=RUN_PLANES), tmp_path / "v.npz",
                      data)


# safetensors header ---------------------------------------------------------------------------------------------

def _check_safetensors(data: bytes) -> None:
    budget = 4 * len(data)
    card = _parse(read_card, data, "w.safetensors", budget)
    if card is not None:
        assert isinstance(card, dict)
    tensors = _parse(read_tensors, data, "w.safetensors", budget)
    if tensors is not None:
        assert isinstance(tensors, dict)
        assert sum(t.numel() * t.element_size() for t in tensors.values()) <= len(data)
    config = _parse(read_config, data, "w.safetensors", budget)
    assert config is None or hasattr(config, "num_hypotheses")


def test_valid_safetensors_parse() -> None:
    assert _parse(read_card, VALID_SAFETENSORS, "w.safetensors", 1 << 20) == {"steps": 3}
    assert set(_parse(read_tensors, VALID_SAFETENSORS, "w.safetensors", 1 << 20)) == {"a.weight", "b.bias"}


@FUZZ
@given(data=st.binary(max_size=512))
def test_random_bytes_as_safetensors(data: bytes) -> None:
    _check_safetensors(data)


@FUZZ
@given(data=st.builds(lambda n, rest: n.to_bytes(8, "little") + rest, st.integers(0, 2 ** 64 - 1),
                      st.binary(max_size=256)))
def test_safetensors_header_length_is_any_number(data: bytes) -> None:
    """The first 8 bytes are the header length: huge values must not make the reader allocate them."""
    _check_safetensors(data)


@FUZZ
@given(data=mutated_binary(VALID_SAFETENSORS))
def test_mutated_safetensors(data: bytes) -> None:
    _check_safetensors(data)


# run.json ------------------------------------------------------------------------------------------------------

def _check_run_json(data: bytes) -> None:
    info = _parse(RunInfo.from_json, data, "run.json", 8 * len(data))
    if info is not None:
        assert isinstance(info, RunInfo)
        assert isinstance(info.model, str) and isinstance(info.scene, str) and isinstance(info.weights, str)
        assert isinstance(info.model_config, dict) and isinstance(info.timings_s, dict)
        for size in (info.size, info.input_size):
            assert isinstance(size, tuple) and len(size) == 2
            assert all(isinstance(n, int) and not isinstance(n, bool) and n > 0 for n in size)
        assert isinstance(info.view_ids, list) and len(set(info.view_ids)) == len(info.view_ids)
        assert all(isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in info.view_ids)
        assert isinstance(info.theta, float) and math.isfinite(info.theta) and 0 < info.theta <= 1
        assert isinstance(info.num_views, int) and info.num_views >= 1
        assert isinstance(info.save_volumes, bool)
        budget = info.stage_memory_mb
        assert budget is None or (isinstance(budget, float) and math.isfinite(budget) and budget > 0)
        assert isinstance(info.upscale, int) and not isinstance(info.upscale, bool) and 1 <= info.upscale <= 4
        assert info.upscale_at in ("all", "edges")


def test_valid_run_json_parses() -> None:
    info = _parse(RunInfo.from_json, VALID_RUN_JSON, "run.json", 1 << 20)
    assert info is not None and info.size == (8, 12) and info.view_ids == [0, 1, 2] and info.upscale == 2
    assert info.upscale_at == "edges"


def test_run_json_without_upscale_is_a_plain_run() -> None:
    """Runs written before --upscale (and --upscale-at) existed read as upscale 1 everywhere."""
    data = json.loads(VALID_RUN_JSON)
    del data["upscale"], data["upscale_at"]
    info = _parse(RunInfo.from_json, json.dumps(data).encode(), "run.json", 1 << 20)
    assert info is not None and info.upscale == 1 and info.upscale_at == "all"


@pytest.mark.parametrize("value", ["edge", "", 2, None, ["edges"]])
def test_run_json_with_a_bad_upscale_at_names_the_field(value, tmp_path) -> None:
    data = json.loads(VALID_RUN_JSON)
    data["upscale_at"] = value
    path = tmp_path / "run.json"
    path.write_text(json.dumps(data))
    with pytest.raises(InputError, match="upscale_at"):
        RunInfo.from_json(path)


JSON_TOKENS = [b"null", b"true", b"false", b"0", b"-1", b"1.5", b"1e999", b"NaN", b"Infinity", b"\"x\"", b"[]",
               b"{}", b"[0, 0]", b"[-3, 4]", b"[1, 2, 3]", b"[true, 1]", b"[1e308, 1]", b"\xef\xbb\xbf", b"\xff",
               b"\"size\": \"ab\", ", b"\"view_ids\": [0, 0], ", b"\"model_config\": [], "]


@st.composite
def mutated_json(draw: st.DrawFn) -> bytes:
    """run.json with one field's value replaced by a hostile token, then random byte edits."""
    data = VALID_RUN_JSON
    if draw(st.booleans()):
        keys = list(json.loads(data))
        key = draw(st.sampled_from(keys)).encode()
        token = draw(st.sampled_from(JSON_TOKENS))
        start = data.index(b"\"" + key + b"\": ") + len(key) + 4
        end = start
        depth = 0
        while end < len(data):  # the end of this value: the next top-level comma or the closing brace
            char = data[end:end + 1]
            depth += char in (b"[", b"{")
            depth -= char in (b"]", b"}")
            if depth < 0 or (depth == 0 and char == b","):
                break
            end += 1
        data = data[:start] + token + data[end:]
    return draw(mutated(data)) if draw(st.booleans()) else data


@FUZZ
@given(data=st.binary(max_size=512))
def test_random_bytes_as_run_json(data: bytes) -> None:
    _check_run_json(data)


@FUZZ
@given(data=mutated_json())
def test_mutated_run_json(data: bytes) -> None:
    _check_run_json(data)
