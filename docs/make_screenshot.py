"""Regenerates docs/workbench.png: the live workbench on the demo's two runs, in headless Chromium.

    ramvsnet demo --out DEMO --no-serve
    python docs/make_screenshot.py DEMO [--out docs/workbench.png] [--colour occlusion]

Starts ``ramvsnet view DEMO/ramvsnet --compare DEMO/casmvsnet`` on a free local port, opens it in the system
Chromium through Playwright (software WebGL, as the browser tests run it) at 1400×900, waits for the fusion count
and a few seconds for the 3D scene to settle, steps back from the first reference camera with the mouse wheel, and
writes the page as a PNG (atomically). Needs ``chromium`` and the
``playwright`` package.
"""

from __future__ import annotations

import argparse
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

CHROMIUM_ARGS = ["--headless=new", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                 "--disable-background-networking", "--no-first-run"]
VIEWPORT = {"width": 1400, "height": 900}


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("demo", type=Path, help="a folder written by `ramvsnet demo --no-serve`")
    parser.add_argument("--out", type=Path, default=Path(__file__).with_name("workbench.png"))
    parser.add_argument("--settle", type=float, default=8.0, help="seconds for the 3D scene to render")
    parser.add_argument("--colour", default=None, help="a point colour mode to pick before the picture (rgb, "
                        "confidence, error, region, occlusion, window; default: the workbench's own, rgb)")
    parser.add_argument("--zoom-out", type=int, default=3, help="mouse-wheel steps back from the first reference "
                        "camera, where the workbench opens, so that the rig is in the picture")
    args = parser.parse_args(argv)
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        print("make_screenshot: error: chromium is not installed", file=sys.stderr)
        return 2
    from playwright.sync_api import sync_playwright

    port = _free_port()
    script = Path(sys.executable).parent / "ramvsnet"
    command = [str(script)] if script.is_file() else [sys.executable, "-m", "ramvsnet"]
    viewer = subprocess.Popen(command + ["view", str(args.demo / "ramvsnet"), "--compare", str(args.demo / "casmvsnet"),
                                         "--host", "127.0.0.1", "--port", str(port)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS, headless=True)
            page = browser.new_context(viewport=VIEWPORT).new_page()
            page.set_default_timeout(120_000)
            deadline = time.time() + 120
            while True:
                try:
                    page.goto(f"http://127.0.0.1:{port}/")
                    break
                except Exception:  # not listening yet
                    if time.time() > deadline or viewer.poll() is not None:
                        raise
                    time.sleep(0.5)
            page.get_by_text("pass fusion").first.wait_for()
            if args.colour is not None:  # the GUI's "colour" dropdown: its label names the control's id
                label = page.locator("label").filter(has_text=re.compile(r"^colour$")).first
                control = page.locator(f"[id='{label.get_attribute('for')}']").first
                if control.evaluate("e => e.tagName") == "SELECT":
                    control.select_option(args.colour)
                else:  # a Mantine select: open it, pick the option
                    control.click()
                    page.get_by_role("option", name=args.colour, exact=True).first.click()
            time.sleep(args.settle)
            page.mouse.move(VIEWPORT["width"] * 0.4, VIEWPORT["height"] * 0.5)
            for _ in range(args.zoom_out):
                page.mouse.wheel(0, 250)
                time.sleep(0.5)
            time.sleep(args.settle / 2)
            notice = page.get_by_text("Software WebGL rendering detected")
            if notice.count():  # the browser's notice about software WebGL, not the workbench's
                notice.first.locator("xpath=ancestor::*[.//button][1]//button").first.click()
                time.sleep(1.0)
            tmp = args.out.with_name(args.out.name + ".tmp.png")
            page.screenshot(path=str(tmp))
            tmp.replace(args.out)
            browser.close()
    finally:
        viewer.send_signal(signal.SIGINT)
        try:
            viewer.wait(20)
        except subprocess.TimeoutExpired:
            viewer.kill()
    print(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
