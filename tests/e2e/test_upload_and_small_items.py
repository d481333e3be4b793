"""Issue 23 items 6 and 9 in a real headless Chromium: an upload through the landing page's form
starts a run with the default settings, shows its progress and the viewer then shows its
detections; saving a preset confirms; the Ground truth checkbox only for a session with ground
truth; Space plays and pauses (the "Mark as" buttons marking the current label:
test_labels_exports.py)."""

from __future__ import annotations

import io
import re
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from tests.e2e.conftest import LiveServer, chromium_page, screenshot
from tests.e2e.test_dashboard import control_id, dismiss_notice, open_tab, poll, wait_viewer
from tests.e2e.test_viewer_per_client import frame_number
from tests.e2e.uploads import private_server, sample_zip, upload_session, with_ground_truth

pytestmark = pytest.mark.e2e

PROGRESS = re.compile(r"Default run (\d+): (queued|running) (\d+) % \((\d+)/(\d+|\?) frames\)")
DONE = re.compile(r"Default run (\d+) done: shown in the viewer\.")
UPLOAD_NAME = "upload-e2e"
GT_NAME = "with-gt-e2e"


@dataclass
class Landing:
    """The module's own server (`private_server`) with a session that has ground truth (8
    uploaded frames), and one landing page on it, that session's viewer connected (the tests
    share it: viewer loads are the slow part)."""

    server: LiveServer
    gt_sid: int
    page: Any


@pytest.fixture(scope="module")
def landing(live_server: LiveServer, playwright_sync: Any, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Landing]:
    gt_zip = with_ground_truth(sample_zip(live_server, 8))
    with private_server(tmp_path_factory.mktemp("e2e-upload")) as own:
        gt_sid, _ = upload_session(own, GT_NAME, gt_zip)
        with chromium_page(playwright_sync, 1440, 900) as page:
            page.goto(f"{own.url}/#session={gt_sid}")
            page.get_by_text(GT_NAME).first.wait_for()
            wait_viewer(page.frame_locator("#viewer"))
            dismiss_notice(page.frame_locator("#viewer"))
            yield Landing(own, gt_sid, page)


def show_session(page: Any, sid: int) -> Any:
    """Click session ``sid``'s row on the landing page; its viewer (a frame locator), connected."""
    page.locator(f"tr.session[data-id='{sid}']").click()
    poll(lambda: page.locator("#viewer").get_attribute("data-sid") == str(sid), 30, f"session {sid}'s viewer shown")
    frame = page.frame_locator("#viewer")
    wait_viewer(frame)
    dismiss_notice(frame)
    return frame


def repeated_zip(data: bytes, times: int) -> bytes:
    """The zip's PNG frames ``times`` over, renumbered (a longer recording: its default run
    takes long enough for the page to show it in progress)."""
    src = zipfile.ZipFile(io.BytesIO(data))
    names = sorted(n for n in src.namelist() if n.endswith(".png"))
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_STORED) as zf:
        for k in range(times):
            for i, n in enumerate(names):
                zf.writestr(f"frames/{k * len(names) + i:04d}.png", src.read(n))
    return buf.getvalue()


def test_upload_form_starts_the_default_run_shows_progress_then_detections(
    live_server: LiveServer, landing: Landing, tmp_path: Path
) -> None:
    own, page = landing.server, landing.page
    zpath = tmp_path / f"{UPLOAD_NAME}.zip"
    zpath.write_bytes(repeated_zip(sample_zip(live_server), 3))  # 120 frames
    # every text the status line shows, in order
    page.evaluate(
        """() => {
            window.uploadTexts = [];
            const el = document.querySelector('#upload-status');
            new MutationObserver(() => window.uploadTexts.push(el.textContent)).observe(
                el, {childList: true, characterData: true, subtree: true});
        }"""
    )
    page.locator("#upload-name").fill(UPLOAD_NAME)
    page.locator("#upload-files").set_input_files(str(zpath))
    page.locator("#upload-form button[type=submit]").click()
    status = page.locator("#upload-status")
    done = poll(lambda: DONE.search(status.inner_text()), 120, "the upload's default run to finish")
    rid = int(done.group(1))
    texts: list[str] = page.evaluate("window.uploadTexts")
    assert any(f'Session "{UPLOAD_NAME}" created with 120 frames.' in t for t in texts), texts
    progress = [m for t in texts if (m := PROGRESS.search(t))]
    assert progress, f"no progress line among {texts}"
    assert all(int(m.group(1)) == rid for m in progress)
    assert page.locator("#upload-progress").evaluate("e => e.value") == 100
    run = own.get(f"/api/runs/{rid}")
    assert (run["status"], run["name"], run["kind"], run["done"]) == ("done", "default", "batch", 120)
    # the default settings: those of the sample session's default run
    assert run["params"] == live_server.get(f"/api/runs/{live_server.run_id}")["params"]
    sid = int(run["session_id"])
    assert own.get(f"/api/sessions/{sid}")["name"] == UPLOAD_NAME

    # the viewer shown is the new session's; at the frame with the most detections its header
    # shows that many (the run's results, not the raw frames' "0 detections")
    frames = own.get(f"/api/runs/{rid}/results", params={"stop": 40})["frames"]
    best = max(frames, key=lambda f: len(f["detections"]))
    n_det = len(best["detections"])
    assert n_det > 0
    assert page.locator("#viewer").get_attribute("data-sid") == str(sid)
    frame = page.frame_locator("#viewer")
    wait_viewer(frame)
    dismiss_notice(frame)
    box = frame.locator(f'[id="{control_id(frame, "Frame")}"]').locator("xpath=../..").locator("input").last
    box.fill(str(best["index"]))
    box.press("Enter")
    frame.get_by_text(re.compile(rf"Frame {best['index']} of 0-119 · t = [\d.]+ s · {n_det} detections")).first.wait_for(timeout=60_000)
    screenshot(page, "upload_default_run")


def key_response(page: Any, key: str) -> str:
    """Press ``key``; what the shown viewer's server answered (playing / paused)."""
    with page.expect_response(lambda r: "/key?key=" in r.url) as info:
        page.keyboard.press(key)
    return str(info.value.json()["done"])


def test_preset_confirms_ground_truth_checkbox_only_with_ground_truth_and_space_plays_pauses(
    live_server: LiveServer, landing: Landing
) -> None:
    own, page = landing.server, landing.page
    # a session without ground truth: the upload above (alone: 8 frames uploaded here)
    sid = next((int(s["id"]) for s in own.get("/api/sessions") if s["name"] == UPLOAD_NAME), None)
    if sid is None:
        sid, _ = upload_session(own, UPLOAD_NAME, sample_zip(live_server, 8))
        page.locator(f"tr.session[data-id='{sid}']").wait_for()  # the list refreshes every 3 s
    assert own.get(f"/api/sessions/{sid}")["has_ground_truth"] is False
    rid = int(own.get(f"/api/sessions/{sid}")["latest_run_id"])
    frame = show_session(page, sid)
    # the layers, but no Ground truth checkbox
    frame.locator(f'[id="{control_id(frame, "Trails")}"]').wait_for(state="visible", timeout=30_000)
    frame.locator(f'[id="{control_id(frame, "Detections")}"]').wait_for(state="visible", timeout=30_000)
    gt = frame.locator("label").filter(has_text=re.compile("^Ground truth$"))
    assert gt.count() == 0 or not gt.first.is_visible()

    # Space on the map plays (the frame advances), Space again pauses
    box = page.locator("#viewer").bounding_box()
    assert box is not None
    page.mouse.click(box["x"] + 200, box["y"] + box["height"] / 2)
    start = frame_number(frame)
    assert key_response(page, "Space") == "playing"
    poll(lambda: frame_number(frame) != start, 60, "the frame advancing after Space")
    assert key_response(page, "Space") == "paused"

    # saving a preset says so; the preset holds the params the Tune tab shows (the run's)
    open_tab(frame, "Tune")
    name = frame.locator("label").filter(has_text=re.compile("^Preset name$")).first.locator("xpath=../../..").locator("input").first
    name.fill("e2e-preset")
    name.press("Enter")
    frame.get_by_role("button", name="Save preset", exact=True).click()
    frame.get_by_text(re.compile(r"✓ Saved preset e2e-preset \(run \d+'s params as shown in Tune\)")).first.wait_for(timeout=30_000)
    saved = own.get("/api/presets/e2e-preset")
    assert saved["params"] == own.get(f"/api/runs/{rid}")["params"]
    dropdown = frame.locator(f'[id="{control_id(frame, "Saved presets")}"]')
    poll(lambda: dropdown.input_value() == "e2e-preset", 30, "the saved preset selected in the list")

    # a session with ground truth: its checkbox is there (its viewer, kept warm)
    assert own.get(f"/api/sessions/{landing.gt_sid}")["has_ground_truth"] is True
    with_gt = show_session(page, landing.gt_sid)
    with_gt.locator(f'[id="{control_id(with_gt, "Ground truth")}"]').wait_for(state="visible", timeout=30_000)
