"""The live workbench driven as a person drives it, in headless Chromium through Playwright: drag the θ slider, click
a pixel in the 3D view, switch A/B, move the plane slider and the slice index. Each test asserts on the page (DOM
text, image sources) and keeps a screenshot.

Uses the system Chromium (``executable_path``; Playwright's own browser download is never needed) with software
WebGL. Skipped when chromium or the playwright package is missing.
"""

from __future__ import annotations

import re
import shutil
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from ramvsnet.io.images import read_image
from tests.workbench.test_viewer_state import make_run, skewed
from workbench.viewer.app import WorkbenchApp
from workbench.viewer.run_data import load_run_data
from workbench.viewer.state import RunViewer

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
playwright_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed (pip install "
                                     "playwright pytest-playwright)")
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (apt-get install -y chromium)")

#: Launch flags of the headless browser: software WebGL (SwiftShader), no sandbox (containers), no network.
CHROMIUM_ARGS = ["--headless=new", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                 "--disable-background-networking", "--no-first-run"]
VIEWPORT = {"width": 1280, "height": 800}
TIMEOUT_MS = 30_000


@pytest.fixture(scope="module")
def app(tmp_path_factory: pytest.TempPathFactory) -> Iterator[WorkbenchApp]:
    data = load_run_data(make_run(tmp_path_factory.mktemp("playwright")))
    workbench = WorkbenchApp([RunViewer(skewed(data, seed=0)), RunViewer(skewed(data, seed=100))], port=0)
    yield workbench
    workbench.stop()


@pytest.fixture(scope="module")
def chromium_browser() -> Iterator[object]:
    with playwright_api.sync_playwright() as playwright:
        chromium = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS, headless=True)
        yield chromium
        chromium.close()


@pytest.fixture
def workbench_page(app: WorkbenchApp, chromium_browser) -> Iterator[object]:
    app.set_run(0)
    app.set_view(app.view_ids[0])
    app.set_theta(0.1)
    context = chromium_browser.new_context(viewport=VIEWPORT)
    tab = context.new_page()
    tab.set_default_timeout(TIMEOUT_MS)
    tab.goto(app.url)
    tab.get_by_text("pass fusion").wait_for()
    yield tab
    context.close()


def image_after(page, label: str):
    """The <img> of the GUI image labelled ``label``."""
    return page.locator(f"xpath=//*[normalize-space(text())='{label}']/following::img[1]")


def text_of(page, needle: str) -> str:
    return page.get_by_text(needle).first.inner_text()


def wait_changed(page, locator, attribute: str | None, before: str) -> str:
    """Wait until ``locator``'s attribute (or inner text) differs from ``before``; return the new value."""
    handle = locator.element_handle()
    page.wait_for_function("([el, attr, old]) => (attr ? el.getAttribute(attr) : el.innerText) !== old",
                           arg=[handle, attribute, before])
    return handle.get_attribute(attribute) if attribute else handle.inner_text()


def screenshot(page, path: Path) -> np.ndarray:
    page.screenshot(path=str(path))
    image = read_image(path).astype(np.float32)
    assert image.shape[:2] == (VIEWPORT["height"], VIEWPORT["width"])
    assert image.std() > 10.0, "the page is a flat colour"
    return image


def slider_thumb(page, label: str):
    """The thumb (role=slider) of the GUI slider whose label starts with ``label``."""
    target = page.locator("label", has_text=label).first.get_attribute("for")
    return page.locator(f"[id='{target}'] [role=slider]")


def settled_box(page, locator, tries: int = 50) -> dict[str, float]:
    """``locator``'s bounding box once two reads 100 ms apart agree: the panel above it can still grow while its images
    and plots arrive, and a drag that starts from a box read before that lands beside the thumb."""
    locator.scroll_into_view_if_needed()
    box = locator.bounding_box()
    for _ in range(tries):
        page.wait_for_timeout(100)
        again = locator.bounding_box()
        if again == box:
            return box
        box = again
    raise AssertionError(f"the element kept moving for {tries / 10:.0f} s: {box}")


def open_folder(page, title: str) -> None:
    page.get_by_text(title, exact=True).first.click()


def test_dragging_theta_changes_depth_image_statistics_and_count(app: WorkbenchApp, workbench_page,
                                                                tmp_path: Path) -> None:
    page = workbench_page
    depth_image = image_after(page, "depth (θ-fused)")
    count = page.locator("p", has_text="pass fusion").first
    stats = page.locator("table").first
    before_src, before_count, before_stats = depth_image.get_attribute("src"), count.inner_text(), stats.inner_text()
    assert re.search(r"[\d,]+ of [\d,]+ points pass fusion", before_count), before_count
    thumb = slider_thumb(page, "θ (|S|")
    box = settled_box(page, thumb)
    track = thumb.locator("xpath=ancestor::*[contains(@class, 'Slider-root')]").bounding_box()
    page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    page.mouse.down()
    page.mouse.move(track["x"] + 0.8 * track["width"], box["y"] + box["height"] / 2, steps=8)
    page.mouse.up()
    page.wait_for_function("el => Number(el.getAttribute('aria-valuenow')) > 0.5", arg=thumb.element_handle())
    after_src = wait_changed(page, depth_image, "src", before_src)
    assert after_src != before_src
    wait_changed(page, count, None, before_count)
    wait_changed(page, stats, None, before_stats)
    assert app.settings.theta > 0.5  # the drag reached the server
    page.wait_for_function("([el, t]) => el.innerText.includes(t)",  # the last update of the drag arrives
                           arg=[count.element_handle(), f"θ = {app.settings.theta:.2f}"])
    screenshot(page, tmp_path / "theta.png")


def test_clicking_a_pixel_in_the_3d_view_moves_the_curves(app: WorkbenchApp, workbench_page, tmp_path: Path) -> None:
    page = workbench_page
    pixel_text = page.locator("p", has_text="pixel (u, v) =").first
    before = pixel_text.inner_text()
    h, w = app.viewer.view(app.settings.view).size
    assert f"({(w - 1) / 2:.1f}, {(h - 1) / 2:.1f})" in before  # starts at the centre
    canvas = page.locator("canvas").first.bounding_box()
    # The page opens looking through the current view's camera, with its vertical fov: a click left of and above
    # the centre of the canvas is a pixel left of and above the image centre.
    x, y = canvas["x"] + 0.3 * canvas["width"], canvas["y"] + 0.35 * canvas["height"]
    page.mouse.click(x, y)
    after = wait_changed(page, pixel_text, None, before)
    u, v = (float(n) for n in re.search(r"\(u, v\) = \(([-\d.]+), ([-\d.]+)\)", after).groups())
    assert u < (w - 1) / 2 and v < (h - 1) / 2, after
    # the pinhole model of the opening view: the click's offset from the centre, in units of half the canvas height,
    # times half the image height (fx = fy in the test scene)
    half = canvas["height"] / 2
    expected_u = (w - 1) / 2 + (x - canvas["x"] - canvas["width"] / 2) / half * h / 2
    expected_v = (h - 1) / 2 + (y - canvas["y"] - half) / half * h / 2
    assert abs(u - expected_u) < 3 and abs(v - expected_v) < 3, (after, expected_u, expected_v)
    assert app.settings.pixel == pytest.approx((u, v), abs=0.25)
    title = page.locator(".gtitle", has_text=", pixel (").first  # the curves panel's (not the θ sweep's)
    page.wait_for_function("([el, t]) => el.textContent.includes(t)",
                           arg=[title.element_handle(), f"pixel ({u:.0f}, {v:.0f})"])
    screenshot(page, tmp_path / "click.png")


def test_ab_switch_plane_slider_and_slice_index(app: WorkbenchApp, workbench_page, tmp_path: Path) -> None:
    page = workbench_page
    depth_image = image_after(page, "depth (θ-fused)")
    before_src = depth_image.get_attribute("src")
    page.locator("label", has_text="run (A/B)").first.click()
    page.get_by_role("option", name=re.compile("^B: ")).click()
    wait_changed(page, depth_image, "src", before_src)
    assert app.settings.run == 1
    screenshot(page, tmp_path / "b.png")

    open_folder(page, "Hypothesis planes")
    plane_image = image_after(page, "P of the plane")
    plane_image.wait_for()
    before_plane = plane_image.get_attribute("src")
    thumb = slider_thumb(page, "plane")
    thumb.focus()
    page.keyboard.press("ArrowRight")
    wait_changed(page, plane_image, "src", before_plane)
    assert app.settings.plane == 1
    assert thumb.get_attribute("aria-valuenow") == "1"

    open_folder(page, "Distance slices")
    title = page.locator(".gtitle", has_text="row").first
    title.wait_for()
    before_title = title.text_content()
    index = slider_thumb(page, "index")
    index.focus()
    page.keyboard.press("ArrowLeft")
    page.wait_for_function("([el, old]) => el.textContent !== old", arg=[title.element_handle(), before_title])
    assert f"row {app.settings.slice_index}" in title.text_content()
    screenshot(page, tmp_path / "slices.png")


def test_browser_closed_mid_update_leaves_the_app_working_for_the_next(app: WorkbenchApp, chromium_browser,
                                                                       tmp_path: Path) -> None:
    """Change θ in a page and close its browser context at once, while the server re-fuses and pushes; a new page
    then opens, and its θ change reaches its depth image."""
    app.set_run(0)
    app.set_view(app.view_ids[0])
    app.set_theta(0.1)
    for _ in range(2):
        context = chromium_browser.new_context(viewport=VIEWPORT)
        leaving = context.new_page()
        leaving.set_default_timeout(TIMEOUT_MS)
        leaving.goto(app.url)
        leaving.get_by_text("pass fusion").wait_for()
        thumb = slider_thumb(leaving, "θ (|S|")
        thumb.focus()
        leaving.keyboard.press("End")  # θ = 1: a re-fusion and a new cloud on the way
        context.close()  # gone mid-update
    context = chromium_browser.new_context(viewport=VIEWPORT)
    try:
        page = context.new_page()
        page.set_default_timeout(TIMEOUT_MS)
        page.goto(app.url)
        page.get_by_text("pass fusion").wait_for()
        depth_image = image_after(page, "depth (θ-fused)")
        count = page.locator("p", has_text="pass fusion").first
        before_src = depth_image.get_attribute("src")
        thumb = slider_thumb(page, "θ (|S|")
        thumb.focus()
        page.keyboard.press("Home")  # θ = 0.01
        wait_changed(page, depth_image, "src", before_src)
        page.wait_for_function("([el, t]) => el.innerText.includes(t)", arg=[count.element_handle(), "θ = 0.01"])
        assert app.settings.theta == pytest.approx(0.01)
        screenshot(page, tmp_path / "after_close.png")
    finally:
        context.close()


def test_theta_diagnostics_plot_follows_the_slider(app: WorkbenchApp, workbench_page, tmp_path: Path) -> None:
    page = workbench_page
    assert app.wait_for_diagnostics(60.0)
    open_folder(page, "θ diagnostics")
    title = page.locator(".gtitle", has_text="last stage").first
    title.wait_for()
    page.wait_for_function("([el, t]) => el.textContent.includes(t)", arg=[title.element_handle(), "θ = 0.10"])
    assert page.get_by_text("lowest AbsRel").count() >= 1
    thumb = slider_thumb(page, "θ (|S|")
    thumb.focus()
    page.keyboard.press("ArrowRight")
    page.wait_for_function("([el, t]) => el.textContent.includes(t)", arg=[title.element_handle(), "θ = 0.11"])
    assert page.locator(".legendtext", has_text="all").count() >= 1
    title.scroll_into_view_if_needed()
    screenshot(page, tmp_path / "diagnostics.png")
