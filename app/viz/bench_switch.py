"""``python -m app bench-switch``: where the time of a session switch goes, in headless Chromium.

The app runs in-process (uvicorn thread, temp data dir) with two simulated lab sessions of
different lengths; Chromium (``/usr/bin/chromium``, or ``ECHOTRACK_CHROMIUM``) opens the landing
page at 1440 x 900 and picks the sessions in turn. Each switch is timed from the click on the
session row to the new viewer's first frame (its header "Frame 0 of 0-N" with N + 1 = the
session's frames), split into: the viewer page's HTML (request to its last byte), the client's
start (page parsed, viser client booted and connected), the server's viewer start (GUI built,
run loaded, first frame drawn and sent) and the client's scene build (messages applied, frame
shown). Prints one line per switch and the medians; bounded by ``--switches`` and a 60 s wait
per switch. The landing page keeps recent viewers warm and pre-loads the next sessions' ones
(``static/app.js``), so a switch normally shows a viewer that is already connected; ``--cold``
times the switch to a viewer page loaded from scratch (nothing kept or pre-loaded). A figure,
not a test: nothing is asserted.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import statistics
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

CHROMIUM = os.environ.get("ECHOTRACK_CHROMIUM", "/usr/bin/chromium")
CHROME_ARGS = ["--headless", "--no-sandbox", "--disable-gpu"]

# Wait in the page until the viewer's header names the new session's frame count; record when.
WAIT_JS = """(n) => {
  const f = document.querySelector('#viewer');
  const d = f && f.contentDocument;
  if (d && d.body && d.body.innerText.includes('of 0-' + (n - 1) + ' ')) { window.__shown = performance.now(); return true; }
  return false;
}"""
# Every session's viewer iframe pre-loaded and showing its first frame.
WARM_JS = """(pairs) => pairs.every(([sid, n]) => {
  const f = document.querySelector(`iframe.viewer[data-sid='${sid}']`);
  const d = f && f.contentDocument;
  return !!(d && d.body && d.body.innerText.includes('of 0-' + (n - 1) + ' '));
})"""
# The iframe's navigation timing on the parent page's clock (ms).
NAV_JS = """() => {
  const w = document.querySelector('#viewer').contentWindow;
  const nav = w.performance.getEntriesByType('navigation')[0];
  const shift = w.performance.timeOrigin - performance.timeOrigin;
  return {start: shift + nav.startTime, response_end: shift + nav.responseEnd,
          dom_ready: shift + nav.domContentLoadedEventEnd, size: nav.transferSize || nav.encodedBodySize,
          origin: performance.timeOrigin};
}"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def run(switches: int, seconds: tuple[float, float], seed: int, cold: bool = False) -> dict[str, Any]:
    import httpx
    import uvicorn
    from playwright.sync_api import sync_playwright

    from app.main import create_app
    from app.settings import load_settings
    from pipeline.sim.scenes import load_scene
    from pipeline.sim.session import simulate_session

    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="echotrack-bench-switch-") as tmp:
        root = Path(tmp)
        for k, dur in enumerate(seconds):
            simulate_session(load_scene("lab"), dur, seed + k, root / "samples" / f"lab-{k}")
        port = _free_port()
        settings = load_settings(data_dir=root / "data", samples_dir=root / "samples", port=port, workers=1)
        app = create_app(settings)
        server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
        thread = threading.Thread(target=server.run, name="bench-uvicorn", daemon=True)
        thread.start()
        url = f"http://127.0.0.1:{port}"
        try:
            with httpx.Client(timeout=30.0) as http:
                deadline = time.monotonic() + 120
                while True:
                    try:
                        sessions = http.get(url + "/api/sessions").json()
                        if len(sessions) == len(seconds) and all(
                            http.get(f"{url}/api/runs/{s['latest_run_id']}").json()["status"] == "done"
                            for s in sessions if s.get("latest_run_id")
                        ) and all(s.get("latest_run_id") for s in sessions):
                            break
                    except httpx.TransportError:
                        pass
                    if time.monotonic() > deadline:
                        raise RuntimeError("the sample sessions were not ready within 120 s")
                    time.sleep(0.2)
            frames = {int(s["id"]): int(s["frame_count"]) for s in sessions}
            ids = sorted(frames)
            hub = app.state.viz
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROME_ARGS)
                try:
                    page = browser.new_page(viewport={"width": 1440, "height": 900})
                    page.goto(url + "/")
                    page.wait_for_function(WAIT_JS, arg=frames[ids[0]], timeout=120_000)
                    if cold:  # time cold switches: no viewer pre-loaded in the background, none kept
                        page.evaluate("() => { window.prewarm = () => {}; clearTimeout(prewarmTimer); }")
                    else:  # as a user who looks at the first session for a while: the others pre-loaded
                        page.wait_for_function(WARM_JS, arg=[[i, frames[i]] for i in ids], timeout=180_000, polling=200)
                    for k in range(switches):
                        sid = ids[(k + 1) % len(ids)]
                        seen = {id(v) for v in hub.viewer(sid).views()} if k >= len(ids) - 1 else set()
                        was_warm = page.evaluate("(sid) => !!document.querySelector(`iframe.viewer[data-sid='${sid}']`)", sid)
                        clicked = page.evaluate(
                            "(sid) => { const t = performance.now(); document.querySelector(`tr.session[data-id='${sid}']`).click(); return t; }",
                            sid,
                        )
                        page.wait_for_function(WAIT_JS, arg=frames[sid], timeout=60_000, polling=20)
                        shown = page.evaluate("() => window.__shown")
                        nav = page.evaluate(NAV_JS)
                        view = next((v for v in reversed(hub.viewer(sid).views()) if id(v) not in seen), None)
                        row = {"switch": k + 1, "session": sid, "frames": frames[sid], "warm": was_warm, "total_ms": shown - clicked}
                        if view is not None and not was_warm:
                            row.update(page_html_ms=nav["response_end"] - clicked, page_kb=nav["size"] / 1e3)
                            created = view.created_at * 1e3 - nav["origin"]
                            sent = view.timings.get("first_frame_sent_at", view.created_at) * 1e3 - nav["origin"]
                            row.update(
                                client_boot_ms=created - nav["response_end"],
                                server_gui_ms=1e3 * view.timings.get("gui_build_s", float("nan")),
                                server_run_ms=1e3 * view.timings.get("show_run_s", float("nan")),
                                server_total_ms=sent - created,
                                client_scene_ms=shown - sent,
                            )
                        rows.append(row)
                        if cold:
                            page.evaluate("(sid) => { for (const id of [...warm.keys()]) if (id !== sid) dropViewer(id); }", sid)
                finally:
                    browser.close()
        finally:
            server.should_exit = True
            thread.join(timeout=20)
    keys = sorted({k for r in rows for k in r if k.endswith("_ms")})
    medians = {k: statistics.median(r[k] for r in rows if k in r) for k in keys}
    return {"switches": rows, "median": medians}


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m app bench-switch", description=__doc__.split("\n\n")[0])
    p.add_argument("--switches", type=int, default=6, help="session switches to time (alternating)")
    p.add_argument("--seconds", type=float, nargs=2, default=(20.0, 25.0), help="lengths of the two sessions (s)")
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--cold", action="store_true", help="no warm viewers: every switch loads a fresh viewer page")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    args = p.parse_args(argv)
    if not Path(CHROMIUM).exists():
        print(f"error: {CHROMIUM} not found (apt-get install chromium, or set ECHOTRACK_CHROMIUM)", file=sys.stderr)
        return 2
    out = run(max(1, args.switches), (float(args.seconds[0]), float(args.seconds[1])), args.seed, cold=args.cold)
    if args.json:
        print(json.dumps(out, sort_keys=True))
        return 0
    for r in out["switches"]:
        print(" ".join(f"{k}={v:.0f}" if isinstance(v, float) else f"{k}={v}" for k, v in r.items()))
    print("median: " + " ".join(f"{k}={v:.0f}" for k, v in out["median"].items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
