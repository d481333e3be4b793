"""Issue 23 in a real headless Chromium: two runs overlaid (A / B) with their labels laid out
without overlap, A / B metrics side by side, the charts' current-frame marker and
click-to-seek, and session switches: to a pre-loaded (warm) viewer, and to a session with no
viewer loaded (the booted viewer is moved to it, no page load)."""

from __future__ import annotations

import re
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from app.viz import layout
from tests.e2e.conftest import LiveServer, screenshot
from tests.e2e.test_dashboard import (
    client_view,
    control_id,
    dismiss_notice,
    open_tab,
    poll,
    wait_viewer,
)
from tests.e2e.test_viewer_per_client import frame_number
from tests.e2e.uploads import sample_zip, upload_session

pytestmark = pytest.mark.e2e


def test_compare_overlay_labels_do_not_overlap_marker_and_seek(live_server: LiveServer, open_browser: Callable[..., Any]) -> None:
    sid, rid = live_server.session_id, live_server.run_id
    # run B: the same params again (same tracks: without the layout A's and B's labels would coincide)
    params = live_server.get(f"/api/runs/{rid}")["params"]
    r = live_server.client.post(f"{live_server.url}/api/sessions/{sid}/runs", json={"params": params, "name": "B"})
    r.raise_for_status()
    rid_b = int(r.json()["id"])
    poll(lambda: live_server.get(f"/api/runs/{rid_b}")["status"] == "done", 120, "run B done")
    frames = live_server.get(f"/api/runs/{rid}/results")["frames"]
    best = max(frames, key=lambda f: len(f["tracks"]))
    n_tracks = len(best["tracks"])
    assert n_tracks >= 1

    page = open_browser(1280, 800)
    page.goto(f"{live_server.url}/viser/s/{sid}/")
    wait_viewer(page)
    dismiss_notice(page)
    box = page.locator(f'[id="{control_id(page, "Frame")}"]').locator("xpath=../..").locator("input").last
    box.fill(str(best["index"]))
    box.press("Enter")
    page.get_by_text(f"Frame {best['index']} of 0-").first.wait_for(timeout=60_000)
    # the viewer shows the newest run (B's twin, rid_b) as A; compare it with the sample's run.
    # The labels are judged as the server sent them to this browser (text, spot, this canvas's
    # scale), not by pixels: B's dots and trails cross label boxes in a screenshot.
    view = client_view(live_server, page)
    page.locator(f'[id="{control_id(page, "Compare with (B)")}"]').click()
    page.get_by_role("option", name=re.compile(f"^run {rid} ")).click()
    frame_tracks = {int(t["id"]) for t in best["tracks"]}

    def laid_out() -> list[tuple[str, float, float]] | None:
        shown = [(h.text, float(h.position[0]), float(h.position[1])) for h in list(view.scene._labels.values()) if h.visible]
        a = {t for t, _, _ in shown if t.startswith("A ")}
        b = {t for t, _, _ in shown if t.startswith("B ")}
        want_b = {f"B ID {i}" for i in frame_tracks}
        return shown if len(a) == n_tracks and b == want_b and view.index == best["index"] else None

    try:
        shown = poll(laid_out, 90, f"A's and B's {n_tracks} labels each", step=0.5)
    finally:
        screenshot(page, "compare-labels")
    # B's labels of the same tracks come on top of A's: each must be a box of its own
    scale, font = view.map_scale(), view.scene.font_scale
    boxes = []
    for text, x, y in shown:
        w, h = layout.label_box_m(text, scale, font)
        boxes.append((x - w / 2, y, x + w / 2, y + h))  # anchored bottom-centre
    for i, a in enumerate(boxes):
        for b in boxes[i + 1 :]:
            assert not (a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]), (shown, a, b)

    # Metrics: A / B side by side, the current-frame marker at the frame's time, click-to-seek
    open_tab(page, "Metrics")
    page.get_by_text(f"Compare: A = run {rid_b}, B = run {rid}").first.wait_for(timeout=60_000)
    marker = page.locator(".echotrack-now").first
    marker.wait_for(state="attached", timeout=60_000)
    poll(lambda: abs(float(marker.get_attribute("data-t") or "nan") - float(best["t"])) < 1e-6, 30, "the marker at the frame's time")
    over = page.locator(".uplot").filter(has=page.locator(".u-title", has_text="Per-frame counts")).locator(".u-over").first
    ob = over.bounding_box()
    assert ob is not None
    over.click(position={"x": ob["width"] * 0.25, "y": ob["height"] / 2})
    times = [float(f["t"]) for f in frames]
    want_t = times[0] + 0.25 * (times[-1] - times[0])
    want = int(np.argmin(np.abs(np.asarray(times) - want_t)))
    poll(lambda: frame_number(page) == want, 60, f"the click on the chart to show frame {want}")
    poll(lambda: abs(float(marker.get_attribute("data-t") or "nan") - times[want]) < 1e-6, 30, "the marker following the seek")


def test_switching_to_a_session_shows_its_preloaded_viewer(live_server: LiveServer, open_browser: Callable[..., Any]) -> None:
    sid = live_server.session_id
    # a second session: the first 8 frames of the sample uploaded again
    sid2, _ = upload_session(live_server, "second", sample_zip(live_server, 8))
    page = open_browser(1440, 900)
    # the background pre-loading (which picks the sessions in list order) started by hand below
    page.add_init_script("window.viewerPolicy = { prewarm: false };")
    page.goto(f"{live_server.url}/#session={sid}")
    wait_viewer(page.frame_locator("#viewer"))
    page.evaluate(f"() => viewerFrame({sid2})")  # what the pre-loading does for the next session
    pre = page.locator(f"iframe.viewer[data-sid='{sid2}']")
    poll(lambda: pre.count() == 1 and pre.get_attribute("data-loaded") == "1", 120, "the second session's viewer pre-loaded")
    page.frame_locator(f"iframe.viewer[data-sid='{sid2}']").get_by_text("Frame 0 of 0-7").first.wait_for(state="attached", timeout=120_000)
    page.locator(f"tr.session[data-id='{sid2}']").click()
    page.frame_locator("#viewer").get_by_text("Frame 0 of 0-7").first.wait_for(timeout=120_000)
    assert page.locator("#viewer").get_attribute("data-sid") == str(sid2)
    # the first session's viewer stays warm (laid out, hidden, connected)
    first = page.locator(f"iframe.viewer[data-sid='{sid}']")
    assert first.count() == 1 and "off" in (first.get_attribute("class") or "")
    origin = first.evaluate("f => f.contentWindow.performance.timeOrigin")
    page.locator(f"tr.session[data-id='{sid}']").click()
    # the switch back shows that viewer as it was: no new page load
    assert page.locator("#viewer").get_attribute("data-sid") == str(sid)
    wait_viewer(page.frame_locator("#viewer"))
    assert page.locator("#viewer").evaluate("f => f.contentWindow.performance.timeOrigin") == origin
    second = page.locator(f"iframe.viewer[data-sid='{sid2}']")
    assert second.count() == 1 and "off" in (second.get_attribute("class") or "")
    # other sessions' viewers are pre-loaded in the background (at most 4 iframes in all)
    page.evaluate("() => { viewerPolicy.prewarm = true; prewarmSoon(); }")
    poll(lambda: page.locator("iframe.viewer").count() >= min(4, len(live_server.get("/api/sessions"))), 120, "pre-loaded viewers")
    assert page.locator("iframe.viewer").count() <= 4


def test_switching_to_a_session_not_preloaded_moves_the_booted_viewer_to_it(
    live_server: LiveServer, open_browser: Callable[..., Any]
) -> None:
    sid = live_server.session_id
    frames = int(live_server.get(f"/api/sessions/{sid}")["frame_count"])
    sid3, _ = upload_session(live_server, "not-preloaded", sample_zip(live_server, 6))
    page = open_browser(1440, 900)
    page.add_init_script("window.viewerPolicy = { prewarm: false };")  # nothing pre-loaded
    page.goto(f"{live_server.url}/#session={sid}")
    wait_viewer(page.frame_locator("#viewer"))
    viewer = page.locator("#viewer")
    origin = viewer.evaluate("f => f.contentWindow.performance.timeOrigin")
    slot = viewer.get_attribute("data-slot")
    assert slot and page.locator("iframe.viewer").count() == 1

    def server_side() -> Any:  # the session whose viewer server the iframe's client talks to
        return viewer.evaluate("f => f.contentWindow.__echotrack && f.contentWindow.__echotrack.sid")

    poll(lambda: server_side() == sid, 60, "the viewer's server side")
    page.locator(f"tr.session[data-id='{sid3}']").click()
    # the same iframe (same page load, same slot) now shows the third session, from its frame 0
    page.frame_locator("#viewer").get_by_text("Frame 0 of 0-5").first.wait_for(timeout=60_000)
    assert viewer.get_attribute("data-sid") == str(sid3) and viewer.get_attribute("data-slot") == slot
    assert viewer.evaluate("f => f.contentWindow.performance.timeOrigin") == origin
    assert page.locator("iframe.viewer").count() == 1
    poll(lambda: server_side() == sid3, 30, "the moved viewer's server side")
    assert page.frame_locator("#viewer").get_by_text(f"of 0-{frames - 1} ").count() == 0  # the old GUI is gone
    # and back: the first session again, in the same page
    page.locator(f"tr.session[data-id='{sid}']").click()
    page.frame_locator("#viewer").get_by_text(f"Frame 0 of 0-{frames - 1} ").first.wait_for(timeout=60_000)
    poll(lambda: server_side() == sid, 30, "the viewer moved back")
    assert viewer.evaluate("f => f.contentWindow.performance.timeOrigin") == origin
    assert page.frame_locator("#viewer").get_by_text("of 0-5 ").count() == 0
