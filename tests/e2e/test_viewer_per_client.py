"""Issue 23 in a real headless Chromium: the full-size map (fitted to the canvas on load, on
resize and in presenter mode), view state per browser (two browser contexts), the keys
(Space, Escape, P)."""

from __future__ import annotations

import io
import re
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from PIL import Image

from tests.e2e.conftest import LiveServer, screenshot
from tests.e2e.test_dashboard import control_id, dismiss_notice, poll, wait_viewer

pytestmark = pytest.mark.e2e

#: viser's GUI panel (control_width "large") floats over the right of the canvas
PANEL_PX = 420
FRAME_NO = re.compile(r"Frame (\d+) of 0-\d+")


def map_extent(png: bytes) -> tuple[int, int]:
    """Width and height (px) of the map image on screen: the bounding box of its pure black
    pixels (the frame's empty range cells; viser's background is dark grey, not black)."""
    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(np.int32)
    black = img.sum(axis=2) < 12
    cols = np.flatnonzero(black.sum(axis=0) > 20)
    rows = np.flatnonzero(black.sum(axis=1) > 20)
    if not len(cols) or not len(rows):
        return (0, 0)
    return int(cols[-1] - cols[0]), int(rows[-1] - rows[0])


def fills(png: bytes, width: float, height: float, share: float = 0.8) -> tuple[int, int] | None:
    """The map's extent when it spans ``share`` of ``width`` or of ``height`` (px), else None."""
    w, h = map_extent(png)
    return (w, h) if (w >= share * width or h >= share * height) else None


def frame_number(scope: Any) -> int:
    text = scope.get_by_text(FRAME_NO).first.inner_text()
    m = FRAME_NO.search(text)
    assert m, text
    return int(m.group(1))


def checkbox(scope: Any, label: str) -> Any:
    return scope.locator(f'[id="{control_id(scope, label)}"]')


def test_map_fills_the_canvas_on_load_resize_and_in_presenter_mode(live_server: LiveServer, open_browser: Callable[..., Any]) -> None:
    page = open_browser(1440, 900)
    # the sample session (other tests add sessions: the newest would be shown otherwise)
    page.goto(f"{live_server.url}/#session={live_server.session_id}")
    frame = page.frame_locator("#viewer")
    wait_viewer(frame)
    dismiss_notice(frame)
    assert page.locator("#viewer").get_attribute("data-sid") == str(live_server.session_id)
    # the server fits the camera once the client has reported its canvas: wait for that
    poll(lambda: page.locator("#viewer").evaluate("f => (f.contentWindow.__echotrackFitted || 0) >= 1"), 60, "the first camera fit")

    def iframe_fills(panel: int) -> tuple[int, int] | None:
        box = page.locator("#viewer").bounding_box()
        assert box is not None
        return fills(page.locator("#viewer").screenshot(), box["width"] - panel, box["height"])

    # on load: the map spans >= 80 % of the canvas left of the GUI panel
    try:
        w0, _ = poll(lambda: iframe_fills(PANEL_PX), 60, "the map fitted to the embedded canvas", step=0.5)
    except AssertionError:
        screenshot(page, "map-fit-failed")
        raise
    # the side panel hidden (menu button): the canvas grows and the map is refitted to it
    page.click("#toggle-side")
    assert not page.locator("#side").is_visible()
    w1, _ = poll(lambda: (g := iframe_fills(PANEL_PX)) and g[0] > w0 + 150 and g, 60, "the map refitted to the wider canvas", step=0.5)
    page.click("#toggle-side")
    # presenter mode: header, side panel and GUI hidden, the map fills the whole window
    page.click("#presenter-on")
    page.wait_for_selector("body.presenter", state="attached", timeout=60_000)
    assert not page.locator("#side").is_visible() and not page.locator("header").is_visible()
    frame.get_by_text("Playback").first.wait_for(state="hidden", timeout=60_000)  # GUI panel minimised
    poll(lambda: fills(page.screenshot(), 1440, 900), 60, "the map filling the window in presenter mode", step=0.5)
    assert page.locator("#presenter-off").is_visible()
    # Escape brings everything back
    page.keyboard.press("Escape")
    page.wait_for_selector("body:not(.presenter)", state="attached", timeout=60_000)
    assert page.locator("#side").is_visible()
    frame.get_by_text("Playback").first.wait_for(state="visible", timeout=60_000)
    poll(lambda: iframe_fills(PANEL_PX), 60, "the map refitted after presenter mode", step=0.5)


def test_two_browsers_have_their_own_frame_layers_playback_and_presenter_mode(live_server: LiveServer, open_browser: Callable[..., Any]) -> None:
    sid = live_server.session_id
    a = open_browser(1280, 800)
    b = open_browser(1280, 800)
    for page in (a, b):
        page.goto(f"{live_server.url}/viser/s/{sid}/")
        wait_viewer(page)
        dismiss_notice(page)
    assert frame_number(a) == 0 and frame_number(b) == 0
    assert checkbox(a, "Trails").is_checked() and checkbox(b, "Trails").is_checked()

    # A: a layer off and another frame
    checkbox(a, "Trails").click()
    poll(lambda: not checkbox(a, "Trails").is_checked(), 30, "A's Trails unticked")
    box = a.locator(f'[id="{control_id(a, "Frame")}"]').locator("xpath=../..").locator("input").last
    box.fill("12")
    box.press("Enter")
    a.get_by_text("Frame 12 of 0-").first.wait_for(timeout=60_000)
    # A: Space (focus on the map) plays; A's frame advances
    a.mouse.click(200, 400)
    a.keyboard.press("Space")
    poll(lambda: frame_number(a) > 12, 60, "A playing after Space")
    # A: presenter mode (P) minimises A's GUI only
    a.keyboard.press("p")
    a.get_by_text("Playback").first.wait_for(state="hidden", timeout=60_000)

    # B saw none of it: its own frame 0, Trails ticked, GUI shown, not playing
    assert checkbox(b, "Trails").is_checked()
    assert b.get_by_text("Playback").first.is_visible()
    assert frame_number(b) == 0
    # B's own change leaves A alone
    checkbox(b, "Track IDs").click()
    poll(lambda: not checkbox(b, "Track IDs").is_checked(), 30, "B's Track IDs unticked")
    a.keyboard.press("Escape")
    a.get_by_text("Playback").first.wait_for(state="visible", timeout=60_000)
    assert checkbox(a, "Track IDs").is_checked() and not checkbox(a, "Trails").is_checked()
    assert frame_number(b) == 0
