"""The allocator setting the console script applies (``ramvsnet.runtime.tune_allocator``)."""

from __future__ import annotations

import os
import subprocess
import sys
import threading

import pytest

from ramvsnet import runtime
from ramvsnet.runtime import large_blocks_mapped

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

    plain = faults("plain", 30) - faults("plain", 10)
    assert plain > 20 * 10_000  # ≈ 16384 more per block
    # none per block: 20 more blocks fault at most a few blocks in once, against 20 × 16384 untuned (seen on a loaded
    # 2-core EPYC: one extra block, and three while two training runs shared the cores), so the bound is a share of
    # the untuned count measured in the same run
    assert faults("tuned", 30) - faults("tuned", 10) < plain / 4


_SCOPED = ("import sys, torch\n"
           "from ramvsnet.runtime import large_blocks_mapped, tune_allocator\n"
           "tune_allocator()\n"
           "def rss_mib():\n"
           "    line = next(l for l in open('/proc/self/status') if l.startswith('VmRSS:'))\n"
           "    return int(line.split()[1]) / 1024\n"
           "def kept_then_freed():\n"  # ten 8 MiB blocks alive together, then all freed
           "    blocks = [torch.ones(1 << 21) for _ in range(10)]\n"
           "    del blocks\n"
           "start = rss_mib()\n"
           "with large_blocks_mapped():\n"
           "    with large_blocks_mapped():\n        kept_then_freed()\n"
           "    inner_ended = rss_mib()\n"
           "    kept_then_freed()\n"
           "mapped = rss_mib()\n"
           "kept_then_freed()\n"
           "print(inner_ended - start, mapped - start, rss_mib() - mapped)")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_large_blocks_mapped_returns_what_a_pass_grew_when_it_is_freed() -> None:
    """80 MiB kept alive, then freed: inside the scope (nested, and after an inner scope ended) the blocks were
    mapped on their own and go back to the system; after the scope the tuned heap grows and keeps them."""
    out = subprocess.run([sys.executable, "-c", _SCOPED], capture_output=True, text=True, check=True,
                         env={**os.environ, "OMP_NUM_THREADS": "1"}).stdout
    inner_ended, mapped, heap = (float(n) for n in out.strip().splitlines()[-1].split())
    assert inner_ended < 16 and mapped < 16
    assert heap > 64


def test_large_blocks_mapped_counts_nested_scopes_from_threads() -> None:
    """mmap stays on while any thread is inside: the count returns to zero however the scopes interleave."""
    entered, release = threading.Barrier(3), threading.Event()

    def inside() -> None:
        with large_blocks_mapped():
            entered.wait()
            release.wait()

    workers = [threading.Thread(target=inside) for _ in range(2)]
    for worker in workers:
        worker.start()
    entered.wait()
    tuned = runtime._TUNED.mallopt is not None
    assert runtime._TUNED.mapped_scopes == (2 if tuned else 0)
    release.set()
    for worker in workers:
        worker.join()
    assert runtime._TUNED.mapped_scopes == 0
