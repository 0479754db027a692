"""The allocator setting the console script applies (``ramvsnet.runtime.tune_allocator``)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

_PROBE = "import ramvsnet; print(ramvsnet.tune_allocator())"


def _probe(**env: str) -> str:
    result = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True, check=True,
                            env={**os.environ, **env})
    return result.stdout.strip()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_tunes_glibc_and_can_be_turned_off() -> None:
    assert _probe() == "True"
    assert _probe(RAMVSNET_MALLOC="default") == "False"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_freed_tensors_are_reused_without_new_page_faults() -> None:
    """64 MB blocks lie above glibc's largest adaptive mmap threshold (32 MB): untuned, each is a fresh mmap that
    faults in its 16384 pages again; tuned, the freed block is reused."""
    code = ("import resource, sys, torch\n"
            "from ramvsnet.runtime import tune_allocator\n"
            "if sys.argv[1] == 'tuned':\n    tune_allocator()\n"
            "torch.empty(1 << 24).fill_(1.0)\n"
            "before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt\n"
            "for _ in range(int(sys.argv[2])):\n    torch.empty(1 << 24).fill_(1.0)\n"  # 64 MB, freed at once
            "print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)")

    def faults(mode: str, blocks: int) -> int:
        out = subprocess.run([sys.executable, "-c", code, mode, str(blocks)], capture_output=True, text=True,
                             check=True, env={**os.environ, "OMP_NUM_THREADS": "1"}).stdout
        return int(out.strip().splitlines()[-1])

    assert faults("plain", 30) - faults("plain", 10) > 20 * 10_000  # ≈ 16384 more per block
    # none per block: 20 more blocks fault at most a block or two in once (seen once on a loaded 2-core EPYC: one
    # extra 16384-page block), against 20 × 16384 untuned
    assert faults("tuned", 30) - faults("tuned", 10) < 3 * 16384
