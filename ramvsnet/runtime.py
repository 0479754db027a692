"""Process-wide settings for tensor workloads: glibc's allocator told to keep freed memory for reuse.

PyTorch's CPU tensors come from ``malloc``. glibc serves every allocation above its mmap threshold (128 kB to
32 MB, adapting) with a fresh ``mmap`` and gives it back with ``munmap`` when freed, and trims the heap top above
128 kB. A forward or a training step allocates and frees hundreds of multi-megabyte temporaries, so each one is
page-faulted in and zero-filled by the kernel again: measured on this project's 2-core machine, a training process
spent 36 % of its CPU time in the kernel, and one 512×640 CasMVSNet forward 0.5 s of system time per forward.
:func:`tune_allocator` turns off mmap for allocations and heap trimming below 2 GB (``mallopt``; the same as the
environment variables ``MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=2147483647``), so freed blocks are reused
without new page faults. The price: memory freed inside the process is not returned to the system until it
exits (the peak resident size is unchanged; resident memory stays near the peak).

The console script calls it at start-up (every command, also under ``torchrun``); library users may call
``ramvsnet.tune_allocator()`` themselves. ``RAMVSNET_MALLOC=default`` leaves the allocator as it is.

The one heap has a price of its own: blocks that stay alive sit between the holes that freed temporaries leave, and
a later block too large for any hole grows the heap. A forward's feature pass is where that happens (each view's
pyramid keeps its three maps and frees its full-resolution temporaries), and it set the forward's peak RSS at about
twice what was alive (bench/RESULTS.md). Inside :func:`large_blocks_mapped`, a block of 1 MiB or more that no free
space of the heap can hold is mapped on its own (and unmapped when freed) instead of growing the heap, so such a
pass leaves no holes behind; ``CascadeMVSNet`` runs its feature pass under it without autograd. Measured on the
2-core EPYC VM (512×640, N = 5, 48/32/8, CasMVSNet's first forward): peak RSS added 440–487 → 369–380 MB, the time
within noise.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import os
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager

__all__ = ["large_blocks_mapped", "tune_allocator"]

_log = logging.getLogger(__name__)

# mallopt parameters (glibc malloc.h)
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
_M_MMAP_MAX = -4
_TRIM_THRESHOLD_BYTES = 2**31 - 1
#: glibc's default cap on the number of mapped blocks (``M_MMAP_MAX``)
_DEFAULT_MMAP_MAX = 65536
#: Blocks from this size up are mapped on their own inside :func:`large_blocks_mapped`.
_MAPPED_BLOCK_BYTES = 1 << 20


class _TunedAllocator:
    """glibc's ``mallopt`` once :func:`tune_allocator` took effect in this process, and the count of threads inside
    :func:`large_blocks_mapped` (mmap is on while it is above zero). The allocator is one per process, so this is."""

    def __init__(self) -> None:
        self.mallopt = None
        self.lock = threading.Lock()
        self.mapped_scopes = 0


_TUNED = _TunedAllocator()


def tune_allocator() -> bool:
    """Keep freed memory for reuse (see the module docstring); True when the setting took effect.

    A no-op (False) off Linux/glibc, or with ``RAMVSNET_MALLOC=default`` in the environment.
    """
    if os.environ.get("RAMVSNET_MALLOC", "").strip().lower() == "default" or not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
        gnu_version = libc.gnu_get_libc_version  # glibc only: musl's mallopt does nothing
    except (OSError, AttributeError):
        return False
    gnu_version.restype = ctypes.c_char_p
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    with _TUNED.lock:
        done = bool(mallopt(_M_MMAP_MAX, 0)) and bool(mallopt(_M_TRIM_THRESHOLD, _TRIM_THRESHOLD_BYTES))
        if done:
            # a fixed threshold for large_blocks_mapped (a set threshold also stops glibc adapting it)
            done = bool(mallopt(_M_MMAP_THRESHOLD, _MAPPED_BLOCK_BYTES))
        _TUNED.mallopt = mallopt if done else None
        if done and _TUNED.mapped_scopes:
            mallopt(_M_MMAP_MAX, _DEFAULT_MMAP_MAX)
    _log.debug(f"allocator tuned: {done} (glibc {gnu_version().decode()})")
    return done


@contextmanager
def large_blocks_mapped() -> Iterator[None]:
    """Inside, a block of 1 MiB or more that the tuned heap's free space cannot hold is mapped on its own and unmapped
    when freed, instead of growing the heap (see the module docstring): for a pass whose long-lived outputs would
    otherwise fragment it. A no-op where :func:`tune_allocator` has not taken effect. Thread-safe: mmap stays on
    while any thread is inside."""
    with _TUNED.lock:
        mallopt = _TUNED.mallopt
        if mallopt is not None:
            _TUNED.mapped_scopes += 1
            if _TUNED.mapped_scopes == 1:
                mallopt(_M_MMAP_MAX, _DEFAULT_MMAP_MAX)
    try:
        yield
    finally:
        if mallopt is not None:
            with _TUNED.lock:
                _TUNED.mapped_scopes -= 1
                if _TUNED.mapped_scopes == 0:
                    mallopt(_M_MMAP_MAX, 0)
