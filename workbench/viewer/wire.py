"""A minimal Python client of viser's websocket protocol (viser 1.1), for tests and the latency benchmark.

Server → client frames: [8 bytes msgpack size][8 bytes compressed size][zstd(msgpack {"messages": [...]})]
[padding][binary buffers]; each message is a dict with a ``type`` (the message class name) whose numpy arrays are
placeholders pointing into the binary buffers. Client → server: a plain msgpack dict with ``type``. The client
announces the subprotocol ``viser-v<version>`` (the server rejects other versions) and, like a browser, reports its
camera first: viser dispatches a client's GUI and click events only once it has.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import msgspec.msgpack
import numpy as np
import zstandard

__all__ = ["WireClient", "WireMessage", "decode_frame"]


@dataclass(frozen=True)
class WireMessage:
    """One decoded server message: its type name, its fields, and when the frame arrived (perf_counter)."""

    type: str
    fields: dict
    received: float


def _resolve(value: object, arrays: list[np.ndarray]) -> object:
    if isinstance(value, dict):
        if "__binary_index" in value and "dtype" in value:
            return arrays[value["__binary_index"]]
        return {k: _resolve(v, arrays) for k, v in value.items()}
    if isinstance(value, list):
        return [_resolve(v, arrays) for v in value]
    return value


def decode_frame(frame: bytes) -> list[dict]:
    """The messages of one server frame; binary placeholders become flat numpy arrays (e.g. points: (3·N,))."""
    inner_size = int.from_bytes(frame[0:8], "little")
    compressed_size = int.from_bytes(frame[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(frame[16:16 + compressed_size], max_output_size=inner_size)
    payload = msgspec.msgpack.decode(inner)
    arrays: list[bytes] = []
    offset = 16 + compressed_size
    for length in payload.get("binaryBufferLengths", ()):
        offset += (8 - offset % 8) % 8
        arrays.append(frame[offset:offset + length])
        offset += length
    messages = []
    for message in payload["messages"]:
        typed = _typed_arrays(message, arrays)
        messages.append(_resolve(message, typed))
    return messages


def _typed_arrays(message: object, raw: list[bytes]) -> list[np.ndarray]:
    """Placeholders carry the dtype; build every buffer's array once with the dtype its placeholder names."""
    out: list[np.ndarray] = [np.frombuffer(b, dtype=np.uint8) for b in raw]

    def visit(value: object) -> None:
        if isinstance(value, dict):
            if "__binary_index" in value and "dtype" in value:
                index = value["__binary_index"]
                out[index] = np.frombuffer(raw[index], dtype=np.dtype(value["dtype"]))
                return
            for v in value.values():
                visit(v)
        elif isinstance(value, list):
            for v in value:
                visit(v)

    visit(message)
    return out


class WireClient:
    """A synchronous websocket client of a viser server: receive and decode messages, send client messages."""

    def __init__(self, url: str, open_timeout: float = 10.0) -> None:
        import viser
        from websockets.sync.client import connect

        self._connection = connect(url, subprotocols=[f"viser-v{viser.__version__}"], open_timeout=open_timeout,
                                   max_size=None, compression=None)
        self.messages: list[WireMessage] = []
        self.send_camera()

    def send_camera(self, position: tuple[float, float, float] = (0.0, 0.0, -1.0),
                    look_at: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        """Report a viewer camera, as a browser does on connecting: viser registers a client (and runs its GUI
        callbacks for it) only after its first camera message."""
        self.send("ViewerCameraMessage", wxyz=(1.0, 0.0, 0.0, 0.0), position=position, fov=1.0, near=0.01,
                  far=1000.0, image_height=800, image_width=1280, look_at=look_at, up_direction=(0.0, -1.0, 0.0))

    def send(self, message_type: str, **fields) -> None:
        self._connection.send(msgspec.msgpack.encode({"type": message_type, **fields}))

    def receive(self, timeout: float) -> list[WireMessage]:
        """Messages of the frames arriving within ``timeout`` seconds (stops at the first quiet gap)."""
        out = []
        deadline = time.perf_counter() + timeout
        while True:
            remaining = deadline - time.perf_counter()
            if remaining <= 0:
                break
            try:
                frame = self._connection.recv(timeout=remaining)
            except TimeoutError:
                break
            now = time.perf_counter()
            out.extend(WireMessage(m["type"], m, now) for m in decode_frame(frame))
        self.messages.extend(out)
        return out

    def wait_for(self, predicate: Callable[[WireMessage], bool], timeout: float) -> WireMessage | None:
        """The first new message satisfying ``predicate`` within ``timeout`` seconds, or None."""
        deadline = time.perf_counter() + timeout
        while time.perf_counter() < deadline:
            try:
                frame = self._connection.recv(timeout=max(deadline - time.perf_counter(), 1e-3))
            except TimeoutError:
                return None
            now = time.perf_counter()
            batch = [WireMessage(m["type"], m, now) for m in decode_frame(frame)]
            self.messages.extend(batch)
            for message in batch:
                if predicate(message):
                    return message
        return None

    def close(self) -> None:
        self._connection.close()

    def __enter__(self) -> WireClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
