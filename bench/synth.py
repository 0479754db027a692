"""Rendering one synthetic scene: 49 views of 512×640 with all 7 lightings, including writing every file.

What is timed (wall clock, ``time.perf_counter``): ``ramvsnet.synth.scene_writer.write_scene`` of scene 0 of
seed 0 with the default :class:`~ramvsnet.synth.config.SynthConfig` (49 views, 512×640, 7 lightings, 192
depth planes) into a fresh temporary folder: layout, ray casting, shading, masks, GT points and their
visibility, view selection, and the PNG/PFM/PLY/text writes (49 × 8 images, 98 masks, 49 depth maps, 49 cam
files, pair.txt, mesh and points), then the rename into place. One run (a single scene takes tens of seconds,
so the start-up cost of the textures, about 0.3 s, is included as a user sees it).

``synth_cpu_s_49x512x640`` is the process CPU time of the same run (all threads): on a shared machine it says
how much of the wall time was work rather than waiting.

``python -m bench.synth`` prints the JSON; ``run()`` returns the dict (``bench/run.py`` merges it).
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

from ramvsnet.synth.config import SynthConfig
from ramvsnet.synth.scene_writer import write_scene


def run() -> dict[str, float]:
    config = SynthConfig(views=49, height=512, width=640, lightings=7, seed=0)
    with tempfile.TemporaryDirectory(prefix="bench-synth-") as tmp:
        start, cpu = time.perf_counter(), time.process_time()
        write_scene(Path(tmp) / "scene", config)
        wall, cpu = time.perf_counter() - start, time.process_time() - cpu
    return {"synth_s_49x512x640": round(wall, 3), "synth_cpu_s_49x512x640": round(cpu, 3)}


if __name__ == "__main__":
    print(json.dumps(run()))
