"""Latency of the θ slider in a real browser: from a θ input in the page to the updated depth image in the page.

Method: the 3-view 512×640 in-memory run of :mod:`bench.theta_latency` (64, 32, 8 planes, random volumes) served by
:class:`workbench.viewer.app.WorkbenchApp` on 127.0.0.1, opened in headless system Chromium (software WebGL,
SwiftShader) through Playwright. Each repeat focuses the θ slider's thumb and presses an arrow key (one 0.01
step), as a person nudging the slider does, and stops the clock when the ``src`` of the "depth (θ-fused)" image in
the page has changed (polled every animation frame). That path is the browser's input handling, the websocket to
viser, θ re-fusion, the point cloud and images pushed back, and the page's decode and React update. Median over
``REPEATS`` changes after one warm-up. Prints JSON: ``theta_browser_ms`` (skipped with a message when chromium or
playwright is missing).
"""

from __future__ import annotations

import json
import shutil
import statistics
import sys
import time

from bench.theta_latency import _run_data
from workbench.viewer.app import WorkbenchApp
from workbench.viewer.state import RunViewer

REPEATS = 7
CHROMIUM_ARGS = ["--headless=new", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                 "--disable-background-networking", "--no-first-run"]


def run() -> dict[str, float]:
    from playwright.sync_api import sync_playwright

    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        raise RuntimeError("chromium is not installed")
    app = WorkbenchApp([RunViewer(_run_data())], port=0)
    try:
        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS, headless=True)
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            page.set_default_timeout(60_000)
            page.goto(app.url)
            page.get_by_text("pass fusion").first.wait_for()
            image = page.locator("xpath=//*[normalize-space(text())='depth (θ-fused)']/following::img[1]")
            target = page.locator("label", has_text="θ (|S|").first.get_attribute("for")
            thumb = page.locator(f"[id='{target}'] [role=slider]")
            latencies = []
            for repeat in range(REPEATS + 1):
                time.sleep(0.5)  # let the previous update (points, curves, slices) settle
                before = image.get_attribute("src")
                thumb.focus()
                start = time.perf_counter()
                page.keyboard.press("ArrowRight")
                page.wait_for_function("([el, old]) => el.getAttribute('src') !== old",
                                       arg=[image.element_handle(), before], polling="raf")
                if repeat:
                    latencies.append(1e3 * (time.perf_counter() - start))
            browser.close()
    finally:
        app.stop()
    return {"theta_browser_ms": statistics.median(latencies)}


if __name__ == "__main__":
    try:
        print(json.dumps(run()))
    except (ImportError, RuntimeError) as error:
        print(f"theta_browser: skipped ({error})", file=sys.stderr)
        sys.exit(0)
