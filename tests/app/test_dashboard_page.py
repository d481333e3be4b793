"""The dashboard pages: the View-tab header counts frames like the Frame slider (0-based
indices); the browser finds an icon at /favicon.ico (no 404 in the console)."""

from __future__ import annotations

import time

from fastapi.testclient import TestClient

from app.viz.viewer import frame_info_text
from tests.app.conftest import N_FRAMES, upload


def test_frame_info_text_is_0_based() -> None:
    assert frame_info_text(68, 480, 17.0, 3, 2) == "**Frame 68 of 0-479** · t = 17.00 s · 3 detections · 2 tracks"
    assert frame_info_text(0, 0, 0.0, 0, 0).startswith("**Frame 0 of 0-0**")


def test_viewer_header_and_slider_show_the_same_frame(client: TestClient, session_zip: bytes) -> None:
    sid = upload(client, session_zip)["session"]["id"]
    viewer = client.app.state.viz.viewer(sid).open_view()  # type: ignore[attr-defined]
    deadline = time.monotonic() + 20
    while not hasattr(viewer, "gui_slider") and time.monotonic() < deadline:
        time.sleep(0.05)
    viewer.set_index(7)
    viewer.render()
    assert int(viewer.gui_slider.value) == 7
    assert viewer.gui_frame_info.content.startswith(f"**Frame 7 of 0-{N_FRAMES - 1}** · t = 1.75 s")


def test_favicon_is_served(client: TestClient) -> None:
    r = client.get("/favicon.ico")
    assert r.status_code == 200 and r.headers["content-type"].startswith("image/svg+xml")
    assert r.content.startswith(b"<svg") and b"</svg>" in r.content
    page = client.get("/").text
    assert '<link rel="icon" href="/static/favicon.svg" type="image/svg+xml">' in page
    assert client.get("/static/favicon.svg").content == r.content
