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
    # the controls show the params of the run shown: the sample's default run is the
    # tracking_tuned profile (faint_min_pixels 300, faint_ratio 0.6; the defaults are 200 / 0)
    page.get_by_text("detect.preprocess", exact=True).first.click()
    faint = page.locator(f'[id="{control_id(page, "faint_min_pixels")}"] [role=slider]')
    poll(lambda: faint.get_attribute("aria-valuenow") == "300", 15, "faint_min_pixels showing the run's 300")
    assert page.locator(f'[id="{control_id(page, "faint_ratio")}"] [role=slider]').get_attribute("aria-valuenow") == "0.6"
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
    shown = live_server.get(f"/api/runs/{live_server.run_id}")["params"]
    assert {k: v for k, v in run["params"].items() if k != "detect"} == {k: v for k, v in shown.items() if k != "detect"}
    assert run["params"]["detect"]["preprocess"] == shown["detect"]["preprocess"]  # what the controls showed
    assert run["params"]["detect"]["split"]["enabled"] is True

    def finished() -> bool:
        return live_server.get(f"/api/runs/{run['id']}")["status"] == "done"

    poll(finished, 30, "the re-run to finish")
    page.get_by_text(f"Run {run['id']} done.").first.wait_for(timeout=15_000)
    screenshot(page, "tune_rerun")


HOLD_FRAMES = 30  # animation frames a key is held (0.5 s at 60 Hz: the camera would turn ~50 deg)


def animation_frames(page: Any, n: int, timeout_s: float = 30.0) -> None:
    """Wait until the page has drawn ``n`` more animation frames (requestAnimationFrame
    callbacks), or fail after ``timeout_s``."""
    done = page.evaluate(
        """([n, ms]) => new Promise((resolve) => {
            let k = 0;
            const tick = () => { k += 1; if (k >= n) resolve(true); else requestAnimationFrame(tick); };
            requestAnimationFrame(tick);
            setTimeout(() => resolve(false), ms);
        })""",
        [n, int(timeout_s * 1000)],
    )
    assert done, f"the page drew fewer than {n} animation frames in {timeout_s} s"


def client_view(live_server: LiveServer, page: Any) -> Any:
    """The server side of this page's viewer (its `ClientView`), found by the client id the
    server gave the page (``window.__echotrack``)."""
    me = poll(lambda: page.evaluate("() => window.__echotrack || null"), 60, "the page's client id")
    viewer = live_server.app.state.viz.viewer(int(me["sid"]))
    return poll(lambda: viewer.view_of(int(me["client"])), 60, "the page's view on the server")


def turned_deg(a: Any, b: Any) -> float:
    """Angle (deg) between two camera orientations given as wxyz quaternions."""
    dot = abs(float(np.dot(np.asarray(a, dtype=float), np.asarray(b, dtype=float))))
    return float(np.degrees(2.0 * np.arccos(min(1.0, dot))))


def test_arrow_key_on_a_focused_slider_moves_the_slider_not_the_map(live_server: LiveServer, open_browser: Callable[..., Any]) -> None:
    """viser 1.1.1's client turns the camera on the arrow keys unless the focus is in an
    <input>; a slider thumb is a <div role="slider">, so ArrowRight on a focused slider used to
    move the slider *and* turn the map. static/viser_keys.js stops camera keys whose target is a
    GUI widget. The camera is judged by the orientation the browser reports to the server (its
    wxyz quaternion), not by pixels: a turn by a multiple of 90 deg leaves a square grid level."""
    page = open_browser()
    page.goto(f"{live_server.url}/viser/s/{live_server.session_id}/")
    wait_viewer(page)
    dismiss_notice(page)
    view = client_view(live_server, page)
    camera = view.client.camera
    thumb = page.locator(f'[id="{control_id(page, "Trail length (s)")}"] [role=slider]')
    value = float(thumb.get_attribute("aria-valuenow"))
    # the server fits the camera to the canvas once the client has reported it: wait for that
    page.wait_for_function("() => (window.__echotrackFitted || 0) >= 1", timeout=60_000)
    start = np.array(camera.wxyz, dtype=float)
    pause = page.get_by_role("button", name="Pause", exact=True).first

    thumb.focus()
    # held for as many frames as the page draws (viser turns the camera 0.1 deg per ms held)
    page.keyboard.down("ArrowRight")
    animation_frames(page, HOLD_FRAMES)
    page.keyboard.up("ArrowRight")
    assert float(thumb.get_attribute("aria-valuenow")) == value + 0.5  # one slider step
    animation_frames(page, HOLD_FRAMES)  # a turn the hold caused is drawn and sent by now
    # a GUI message after it: once the server has it, every camera message sent before it has
    # arrived too (one websocket, in order)
    clicks: list[Any] = []
    view.gui_play.on_click(clicks.append)
    pause.click()
    poll(lambda: clicks, 30, "the Pause click to reach the server")
    assert turned_deg(camera.wxyz, start) < 0.5, f"the map turned {turned_deg(camera.wxyz, start):.1f} deg while the slider had the focus"

    # anywhere else (here the button just clicked, which keeps the focus) the same key turns it
    assert page.evaluate("document.activeElement.tagName") == "BUTTON"
    page.keyboard.down("ArrowRight")
    try:
        poll(lambda: turned_deg(camera.wxyz, start) > 2.0, 60, "the camera to turn on ArrowRight with the focus on a button", step=0.05)
    finally:
        page.keyboard.up("ArrowRight")


def start_stream(page: Any, source: int, rate: float) -> None:
    page.locator("#live-source").select_option(str(source))
    page.locator("#live-rate").fill(str(rate))
    page.locator("#live-start").click()


def test_live_stream_sends_the_source_times_and_says_when_it_stopped(live_server: LiveServer, open_browser: Callable[..., Any]) -> None:
    """The landing page's *Live stream* posts the source's own frame times (a 2.5 s gap stays;
    it used to post index / rate), and Stop pressed while a frame is in flight ends with
    "Session N: stopped after K frames." (a late tick used to overwrite it with "Streaming ...")."""
    src = live_server.session_id
    times = [0.0, 0.25, 0.5, 3.0, 3.25]
    gappy = int(live_server.client.post(live_server.url + "/api/sessions", json={"name": "gappy"}).json()["id"])
    for i, t in enumerate(times):
        png = live_server.client.get(f"{live_server.url}/api/sessions/{src}/frames/{i}").content
        r = live_server.client.post(f"{live_server.url}/api/sessions/{gappy}/frames", params={"t": t}, content=png)
        assert r.status_code == 201, r.text
    page = open_browser()
    page.goto(live_server.url + "/")
    page.locator(f'#live-source option[value="{gappy}"]').wait_for(state="attached")
    start_stream(page, gappy, 8)
    status = page.locator("#live-status")
    done = poll(lambda: re.fullmatch(r"Session (\d+): stream finished after 5 frames\.", status.inner_text()), 30, "the stream to finish")
    target = int(done.group(1))
    assert live_server.get(f"/api/sessions/{target}/frames")["times"] == times  # at 8 Hz it was 0, 0.125, ...

    start_stream(page, src, 4)
    poll(lambda: status.inner_text().startswith("Streaming to session"), 30, "the stream to start")
    # Stop exactly while a frame is in flight (read or being posted)
    page.evaluate(
        """() => new Promise((resolve) => {
            const check = () => {
                if (state.live && state.live.busy) { window.stoppedLive = state.live; stopLive(); resolve(true); }
                else setTimeout(check, 1);
            };
            check();
        })"""
    )
    # the frame in flight lands (the stream object the page let go of is no longer busy), then
    # a few more turns of the page's loop: nothing may write the status afterwards
    poll(lambda: page.evaluate("() => !window.stoppedLive.busy"), 30, "the frame in flight to land")
    animation_frames(page, 10)
    got = re.fullmatch(r"Session (\d+): stopped after (\d+) frames\.", status.inner_text())
    assert got, status.inner_text()
    assert int(got.group(2)) == live_server.get(f"/api/sessions/{got.group(1)}")["frame_count"]
    # Stop also ends the stream's live run: the session no longer shows as live
    def ended() -> Any:
        s = live_server.get(f"/api/sessions/{got.group(1)}")
        return s if s["live_run_id"] is None else None

    sess = poll(ended, 30, "the live run to end")
    run = live_server.get(f"/api/runs/{sess['last_run_id']}")
    assert run["kind"] == "live" and run["status"] == "done" and run["done"] == int(got.group(2))
    # ... with the source's params (the sample's tuned profile), not the defaults
    src_params = live_server.get(f"/api/runs/{live_server.get(f'/api/sessions/{src}')['latest_run_id']}")["params"]
    assert run["params"] == src_params
