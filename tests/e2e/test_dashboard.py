"""The dashboard in a real headless Chromium against the live app (see conftest.py)."""

from __future__ import annotations

import io
import re
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from PIL import Image

from tests.e2e.conftest import LiveServer, screenshot

pytestmark = pytest.mark.e2e

FRAME_INFO = re.compile(r"Frame \d+ of 0-\d+")


def wait_viewer(scope: Any) -> None:
    """Wait until the viser GUI is connected and has drawn its first frame info."""
    scope.get_by_text(FRAME_INFO).first.wait_for(state="visible", timeout=40_000)


def dismiss_notice(scope: Any) -> None:
    """Close viser's "software WebGL" notification if it is shown (it covers the map)."""
    btn = scope.locator(".mantine-Notification-closeButton")
    if btn.count():
        btn.first.click()


def open_tab(scope: Any, name: str) -> None:
    scope.locator(f'[title="{name}"]').first.click()


def control_id(scope: Any, label: str) -> str:
    lab = scope.locator("label").filter(has_text=re.compile(f"^{re.escape(label)}$")).first
    fid = lab.get_attribute("for")
    assert fid, f"no control labelled {label!r}"
    return fid


def map_colour_pixels(png: bytes, box: tuple[int, int, int, int]) -> dict[str, float]:
    """Shares of non-black, red-band and blue-band pixels inside ``box`` (x0, y0, x1, y1)."""
    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(np.int32)
    x0, y0, x1, y1 = box
    roi = img[y0:y1, x0:x1]
    r, g, b = roi[..., 0], roi[..., 1], roi[..., 2]
    n = max(1, r.size)
    return {
        "non_black": float(((r + g + b) > 60).sum() / n),
        "red": float(((r > 150) & (g < 110) & (b < 110)).sum() / n),
        "blue": float(((b > 150) & (r < 110)).sum() / n),
    }


def poll(fn: Callable[[], Any], timeout: float, what: str, step: float = 0.25) -> Any:
    deadline = time.monotonic() + timeout
    while True:
        got = fn()
        if got:
            return got
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(step)


def test_landing_page_embeds_viewer_and_canvas_renders_frame(live_server: LiveServer, open_browser: Callable[..., Any]) -> None:
    page = open_browser()
    failed: list[str] = []  # no request of the page or the viewer fails (e.g. /favicon.ico 404)
    page.on("response", lambda r: failed.append(f"{r.status} {r.url}") if r.status >= 400 else None)
    page.goto(live_server.url + "/")
    page.get_by_text("lab-e2e").first.wait_for()
    assert page.locator("#health").inner_text().startswith("server ok")
    frame = page.frame_locator("#viewer")
    wait_viewer(frame)
    dismiss_notice(frame)
    # Jump to a frame with a walker (typing into the frame slider's number box), then check the
    # canvas pixels: the grayscale frame and the PaTS bands must be drawn.
    frame.locator(f'[id="{control_id(frame, "Frame")}"]').locator("xpath=../..").locator("input").last.fill("12")
    frame.locator(f'[id="{control_id(frame, "Frame")}"]').locator("xpath=../..").locator("input").last.press("Enter")
    frame.get_by_text("Frame 12 of 0-").first.wait_for()  # the header shows the slider's 0-based index
    box = page.locator("#viewer").bounding_box()
    assert box is not None
    # The map occupies the part of the iframe left of the GUI panel (~410 px).
    roi = (int(box["x"]) + 10, int(box["y"]) + 10, int(box["x"] + box["width"]) - 430, int(box["y"] + box["height"]) - 10)

    def rendered() -> dict[str, float] | None:
        shares = map_colour_pixels(page.screenshot(), roi)
        return shares if shares["non_black"] > 0.02 and (shares["blue"] + shares["red"]) > 0.0005 else None

    shares = poll(rendered, 30, "the frame and its PaTS bands in the canvas", step=0.5)
    assert shares["non_black"] > 0.02
    path = screenshot(page, "dashboard")
    assert path.stat().st_size > 10_000
    assert failed == []


def test_label_in_gui_reaches_rest_and_second_browser(live_server: LiveServer, open_browser: Callable[..., Any]) -> None:
    sid = live_server.session_id
    rid = live_server.session_id and live_server.get(f"/api/sessions/{sid}")["latest_run_id"]
    tracks = live_server.get(f"/api/runs/{rid}/tracks", params={"points": "false"})["tracks"]
    assert tracks, "the sample run has no tracks to label"
    tid = int(tracks[0]["id"])

    a = open_browser()
    b = open_browser()
    for page in (a, b):
        page.goto(f"{live_server.url}/viser/s/{sid}/")
        wait_viewer(page)
        dismiss_notice(page)
        open_tab(page, "Label")

    # Browser A: pick the track in the list, mark it pedestrian.
    a.locator(f'[id="{control_id(a, "Track")}"]').click()
    a.get_by_role("option", name=str(tid), exact=True).click()
    a.get_by_text(f"ID {tid}").first.wait_for()
    a.locator("button").filter(has_text=re.compile("^pedestrian$")).click()

    def labelled() -> bool:
        labels = live_server.get(f"/api/runs/{rid}/labels")["labels"]
        return any(int(x["track_id"]) == tid and x["label"] == "pedestrian" for x in labels)

    poll(labelled, 15, "the label through REST")
    # Browser B sees the label in its counts and table without reloading.
    b.get_by_text(re.compile(r"· 1 pedestrian ·")).first.wait_for(timeout=15_000)
    screenshot(a, "label_browser_a")
    screenshot(b, "label_browser_b")


def test_threshold_slider_changes_params_and_starts_rerun(live_server: LiveServer, open_browser: Callable[..., Any]) -> None:
    sid = live_server.session_id
    before = {int(r["id"]) for r in live_server.get(f"/api/sessions/{sid}/runs")}
    page = open_browser()
    page.goto(f"{live_server.url}/viser/s/{sid}/")
    wait_viewer(page)
    dismiss_notice(page)
    open_tab(page, "Tune")
    thumb = page.locator(f'[id="{control_id(page, "red_min")}"] [role=slider]')
    assert thumb.get_attribute("aria-valuenow") == "5"
    thumb.focus()
    page.keyboard.press("ArrowRight")  # red_min 5 -> 6 (one slider step)
    assert thumb.get_attribute("aria-valuenow") == "6"

    def new_run() -> dict[str, Any] | None:
        runs = [r for r in live_server.get(f"/api/sessions/{sid}/runs") if int(r["id"]) not in before]
        return runs[-1] if runs else None

    run = poll(new_run, 15, "a re-run after moving the slider")
    assert run["params"]["detect"]["pats"]["red_min"] == 6
    assert run["params"]["detect"]["pats"]["score_max"] == 10  # the rest unchanged

    def finished() -> bool:
        return live_server.get(f"/api/runs/{run['id']}")["status"] == "done"

    poll(finished, 30, "the re-run to finish")
    page.get_by_text(f"Run {run['id']} done.").first.wait_for(timeout=15_000)
    screenshot(page, "tune_rerun")
