"""Whole commands as a user waits for them: ``infer`` and ``record`` per view, and ``view``'s first page (issue 15).

Method:

- Scene: ``ramvsnet synth`` (one scene, :data:`VIEWS` views of 512×640, one lighting, seed 7), made once per run of
  this benchmark in a temporary folder (not timed).
- ``infer_command_s_per_view_512x640``: the whole ``ramvsnet infer SCENE --out RUN --save-volumes --quiet`` as a
  subprocess (the bundled RA-MVSNet weights, N = 5, the default plane count and precision), wall time from start
  to exit divided by the views. Inner figures from the run's own ``run.json`` timings, named as inner:
  ``infer_inner_forward_s_per_view_512x640`` (the network), ``infer_inner_write_s_per_view_512x640`` (depth,
  confidence and volume files, written in a thread beside the next forward since 2026-12-22: time in that thread)
  and ``infer_inner_write_wait_s_per_view_512x640`` (what the loop waited for those writes); the rest of the wall
  time is start-up (imports, weights) and reading the scene.
- ``record_command_s_per_view_512x640``: the whole ``ramvsnet record RUN --out FILE.rrd --quiet`` on that run
  (volumes included), wall time / views.
- ``view_first_page_s_512x640``: from starting ``ramvsnet view RUN --host 127.0.0.1 --port P`` to the first HTTP
  200 of its page (``GET /``, polled every 20 ms); ``view_first_scene_s_512x640``: to the first websocket client
  (:class:`workbench.viewer.wire.WireClient`, as a browser speaks it) having decoded the current view's point cloud
  and the point-count line, and the command having printed its "serving" line (as ``bench.large_view`` times its
  opening).

Each command runs :data:`REPEATS` times (the first ``infer`` also warms the page cache of the scene); the figures
are medians. ``python -m bench.commands`` prints the JSON; ``run()`` returns the dict (``bench/run.py`` merges
it). A figure that could not be measured is None (left out by ``bench/run.py``), with the reason on stderr.
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

VIEWS = 8
HEIGHT, WIDTH = 512, 640
REPEATS = 3
SIZE = f"{HEIGHT}x{WIDTH}"


def _script() -> list[str]:
    script = Path(sys.executable).parent / "ramvsnet"
    return [str(script)] if script.is_file() else [sys.executable, "-m", "ramvsnet"]


def _timed(args: list[str]) -> float:
    start = time.perf_counter()
    subprocess.run(_script() + args, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    return time.perf_counter() - start


def _first_page(run_dir: Path) -> tuple[float, float]:
    """(s to the page's first HTTP 200, s to the first client's scene) of one ``ramvsnet view``."""
    from bench.viewer_session import ViewerProcess, connect, free_port, is_cloud, markdown_text, wait_for_message

    port = free_port()
    viewer = ViewerProcess(run_dir, port)
    try:
        page = None
        while page is None:
            viewer.check_alive()
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=5) as response:
                    if response.status == 200:
                        page = time.perf_counter() - viewer.start
            except OSError:
                time.sleep(0.02)
        client = connect(viewer, f"ws://127.0.0.1:{port}", 120.0)
        try:
            seen: dict[str, float] = {}

            def ready(message) -> bool:
                if is_cloud("/cloud/current")(message):
                    seen["current"] = message.received
                elif "pass fusion" in markdown_text(message):
                    seen["count"] = message.received
                return len(seen) == 2

            wait_for_message(client, ready, 120.0, "initial scene")
            while viewer.line_time("serving") is None:
                viewer.check_alive()
                client.receive(0.05)
            scene = max(max(seen.values()), viewer.line_time("serving")) - viewer.start
        finally:
            client.close()
        return page, scene
    finally:
        viewer.stop()


def run() -> dict[str, float | None]:
    out: dict[str, float | None] = {}
    with tempfile.TemporaryDirectory(prefix="ramvsnet-commands-bench-") as tmp:
        root = Path(tmp)
        subprocess.run(_script() + ["synth", str(root / "scenes"), "--scenes", "1", "--views", str(VIEWS),
                                    "--height", str(HEIGHT), "--width", str(WIDTH), "--seed", "7",
                                    "--lightings", "1", "--quiet"], check=True, stdout=subprocess.DEVNULL)
        scene = root / "scenes" / "scene_0000"
        walls, forward, write, wait = [], [], [], []
        for i in range(REPEATS):
            run_dir = root / f"run{i}"
            walls.append(_timed(["infer", str(scene), "--out", str(run_dir), "--save-volumes", "--quiet"]))
            timings = json.loads((run_dir / "run.json").read_text())["timings_s"]
            forward.append(timings["forward_s"] / VIEWS)
            write.append(timings["write_s"] / VIEWS)
            wait.append(timings.get("write_wait_s", timings["write_s"]) / VIEWS)  # older runs wrote inline
        out[f"infer_command_s_per_view_{SIZE}"] = statistics.median(walls) / VIEWS
        out[f"infer_inner_forward_s_per_view_{SIZE}"] = statistics.median(forward)
        out[f"infer_inner_write_s_per_view_{SIZE}"] = statistics.median(write)
        out[f"infer_inner_write_wait_s_per_view_{SIZE}"] = statistics.median(wait)
        run_dir = root / "run0"
        records = [_timed(["record", str(run_dir), "--out", str(root / f"rec{i}.rrd"), "--quiet"])
                   for i in range(REPEATS)]
        out[f"record_command_s_per_view_{SIZE}"] = statistics.median(records) / VIEWS
        try:
            pages, scenes = zip(*(_first_page(run_dir) for _ in range(REPEATS)))
            out[f"view_first_page_s_{SIZE}"] = statistics.median(pages)
            out[f"view_first_scene_s_{SIZE}"] = statistics.median(scenes)
        except (RuntimeError, OSError) as error:
            print(f"bench.commands: view not measured: {error}", file=sys.stderr)
            out[f"view_first_page_s_{SIZE}"] = out[f"view_first_scene_s_{SIZE}"] = None
    return out


def main() -> int:
    print(json.dumps(run(), indent=2, sort_keys=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
