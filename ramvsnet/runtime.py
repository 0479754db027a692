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
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import os
import sys

__all__ = ["tune_allocator"]

_log = logging.getLogger(__name__)

# mallopt parameters (glibc malloc.h)
_M_TRIM_THRESHOLD = -1
_M_MMAP_MAX = -4
_TRIM_THRESHOLD_BYTES = 2**31 - 1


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
    done = bool(mallopt(_M_MMAP_MAX, 0)) and bool(mallopt(_M_TRIM_THRESHOLD, _TRIM_THRESHOLD_BYTES))
    _log.debug(f"allocator tuned: {done} (glibc {gnu_version().decode()})")
    return done
