"""``python -m app bench-switch``: where the time of a session switch goes, in headless Chromium.

The app runs in-process (uvicorn thread, temp data dir) with two simulated lab sessions of
different lengths; Chromium (``/usr/bin/chromium``, or ``ECHOTRACK_CHROMIUM``) opens the landing
page at 1440 x 900 and picks the sessions in turn. Each switch is timed from the click on the
session row to the new viewer's first frame (its iframe shown and its header "Frame 0 of 0-N"
with N + 1 = the session's frames). Three kinds of switch (``--kinds``, the landing page's
``window.viewerPolicy`` set before it loads, see ``static/app.js``):

- ``warm``: every session's viewer pre-loaded; the switch shows an iframe that has its frame.
- ``moved``: nothing pre-loaded (a session the page has not loaded): the one booted iframe is
  moved to the picked session (``POST /viser/slots/{slot}``, its viser client reconnects).
  Split into the move request, the client's reconnect (socket closed, new one at the proxy),
  its first camera message (viser builds a viewer only then: ``upstream``), the server's viewer
  start (GUI built, run loaded, first frame drawn and sent) and the client's scene build.
- ``fresh``: nothing pre-loaded or reused: a new iframe loads the viewer page and boots a viser
  client (what a page's very first viewer costs); split into the page's HTML, the client's boot,
  the server's start and the scene build.

Prints one line per switch and the medians per kind; bounded by ``--switches`` per kind and a
60 s wait per switch. A figure, not a test: nothing is asserted.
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
  if (d && d.body && !f.classList.contains('off') && d.body.innerText.includes('of 0-' + (n - 1) + ' ')) { window.__shown = performance.now(); return true; }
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


# The last re-point request of the landing page, on its clock (ms).
REPOINT_JS = """() => {
  const r = performance.getEntriesByType('resource').filter((e) => e.name.includes('/viser/slots/'));
  return r.length ? r[r.length - 1].responseEnd : null;
}"""
#: how the landing page treats viewers in each kind of switch (window.viewerPolicy, static/app.js)
KINDS = {
    # every session's viewer pre-loaded: the switch shows an iframe that already has its frame
    "warm": {"maxWarm": 4, "prewarm": True, "reuse": True},
    # nothing pre-loaded: the one booted iframe is moved to the picked session (no client boot)
    "moved": {"maxWarm": 4, "prewarm": False, "reuse": True},
    # nothing pre-loaded, no reuse: a new iframe boots a viser client (a page's first viewer)
    "fresh": {"maxWarm": 4, "prewarm": False, "reuse": False},
}


def _serve(seconds: Sequence[float], seed: int, root: Path) -> tuple[Any, Any, threading.Thread, str, dict[int, int]]:
    import httpx
    import uvicorn

    from app.main import create_app
    from app.settings import load_settings
    from pipeline.sim.scenes import load_scene
    from pipeline.sim.session import simulate_session

    for k, dur in enumerate(seconds):
        simulate_session(load_scene("lab"), dur, seed + k, root / "samples" / f"lab-{k}")
    port = _free_port()
    settings = load_settings(data_dir=root / "data", samples_dir=root / "samples", port=port, workers=1)
    app = create_app(settings)
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, name="bench-uvicorn", daemon=True)
    thread.start()
    url = f"http://127.0.0.1:{port}"
    with httpx.Client(timeout=30.0) as http:
        deadline = time.monotonic() + 120
        while True:
            try:
                sessions = http.get(url + "/api/sessions").json()
                if len(sessions) == len(seconds) and all(s.get("latest_run_id") for s in sessions) and all(
                    http.get(f"{url}/api/runs/{s['latest_run_id']}").json()["status"] == "done" for s in sessions
                ):
                    break
            except httpx.TransportError:
                pass
            if time.monotonic() > deadline:
                raise RuntimeError("the sample sessions were not ready within 120 s")
            time.sleep(0.2)
    return app, server, thread, url, {int(s["id"]): int(s["frame_count"]) for s in sessions}


def run(switches: int, seconds: tuple[float, ...], seed: int, kinds: Sequence[str] = ("warm", "moved")) -> dict[str, Any]:
    """Time ``switches`` session switches of each kind in ``kinds`` (see `KINDS`)."""
    from playwright.sync_api import sync_playwright

    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="echotrack-bench-switch-") as tmp:
        app, server, thread, url, frames = _serve(seconds, seed, Path(tmp))
        ids = sorted(frames)
        hub = app.state.viz
        try:
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROME_ARGS)
                try:
                    for kind in kinds:
                        page = browser.new_page(viewport={"width": 1440, "height": 900})
                        try:
                            rows.extend(_time_kind(page, hub, url, kind, frames, ids, switches))
                        finally:
                            page.close()
                finally:
                    browser.close()
        finally:
            server.should_exit = True
            thread.join(timeout=20)
    out: dict[str, Any] = {"switches": rows, "median": {}}
    for kind in kinds:
        mine = [r for r in rows if r["kind"] == kind]
        keys = sorted({k for r in mine for k in r if k.endswith("_ms")})
        out["median"][kind] = {k: statistics.median(r[k] for r in mine if k in r) for k in keys}
    return out


def _time_kind(page: Any, hub: Any, url: str, kind: str, frames: dict[int, int], ids: list[int], switches: int) -> list[dict[str, Any]]:
    policy = KINDS[kind]
    page.add_init_script(f"window.viewerPolicy = {json.dumps(policy)};")
    page.goto(url + "/")
    page.wait_for_function(WAIT_JS, arg=frames[ids[0]], timeout=120_000)
    if policy["prewarm"]:  # as a user who looks at the first session for a while: the others pre-loaded
        page.wait_for_function(WARM_JS, arg=[[i, frames[i]] for i in ids], timeout=180_000, polling=200)
    rows: list[dict[str, Any]] = []
    for k in range(switches):
        sid = ids[(k + 1) % len(ids)]
        if not policy["prewarm"]:  # nothing pre-loaded or kept but the shown viewer
            page.evaluate("(sid) => { for (const id of [...warm.keys()]) if (id !== state.selected) dropViewer(id); }", sid)
        seen = {id(v) for v in hub.viewer(sid).views()}
        was_warm = page.evaluate("(sid) => !!document.querySelector(`iframe.viewer[data-sid='${sid}']`)", sid)
        clicked = page.evaluate(
            "(sid) => { const t = performance.now(); document.querySelector(`tr.session[data-id='${sid}']`).click(); return t; }",
            sid,
        )
        page.wait_for_function(WAIT_JS, arg=frames[sid], timeout=60_000, polling=20)
        shown = page.evaluate("() => window.__shown")
        nav = page.evaluate(NAV_JS)
        view = next((v for v in reversed(hub.viewer(sid).views()) if id(v) not in seen), None)
        row: dict[str, Any] = {"kind": kind, "switch": k + 1, "session": sid, "frames": frames[sid], "warm": was_warm, "total_ms": shown - clicked}
        if view is not None and not was_warm:
            created = view.created_at * 1e3 - nav["origin"]
            sent = view.timings.get("first_frame_sent_at", view.created_at) * 1e3 - nav["origin"]
            if nav["start"] > clicked:  # a new page: its HTML, then the client's boot
                row.update(page_html_ms=nav["response_end"] - clicked, page_kb=nav["size"] / 1e3)
                row.update(client_boot_ms=created - nav["response_end"])
            else:  # a booted client moved: the re-point request, then its reconnect
                moved = page.evaluate(REPOINT_JS)
                slot = page.evaluate("() => document.querySelector('#viewer').dataset.slot")
                arrived = hub.slots.connected_at.get(slot, float("nan")) * 1e3 - nav["origin"]
                if moved is not None and moved > clicked:
                    row.update(repoint_ms=moved - clicked, reconnect_ms=arrived - moved, upstream_ms=created - arrived)
            row.update(
                server_gui_ms=1e3 * view.timings.get("gui_build_s", float("nan")),
                server_run_ms=1e3 * view.timings.get("show_run_s", float("nan")),
                server_total_ms=sent - created,
                client_scene_ms=shown - sent,
            )
        rows.append(row)
    return rows


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m app bench-switch", description=__doc__.split("\n\n")[0])
    p.add_argument("--switches", type=int, default=5, help="session switches of each kind to time (alternating)")
    p.add_argument("--seconds", type=float, nargs=2, default=(20.0, 25.0), help="lengths of the two sessions (s)")
    p.add_argument("--seed", type=int, default=7)
    p.add_argument(
        "--kinds", nargs="+", choices=sorted(KINDS), default=["warm", "moved"],
        help="kinds of switch to time: warm = the session's viewer pre-loaded; moved = nothing pre-loaded, "
        "the booted viewer is moved to the session; fresh = nothing pre-loaded or reused, a new viewer page",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    args = p.parse_args(argv)
    if not Path(CHROMIUM).exists():
        print(f"error: {CHROMIUM} not found (apt-get install chromium, or set ECHOTRACK_CHROMIUM)", file=sys.stderr)
        return 2
    out = run(max(1, args.switches), (float(args.seconds[0]), float(args.seconds[1])), args.seed, kinds=args.kinds)
    if args.json:
        print(json.dumps(out, sort_keys=True))
        return 0
    for r in out["switches"]:
        print(" ".join(f"{k}={v:.0f}" if isinstance(v, float) else f"{k}={v}" for k, v in r.items()))
    for kind, med in out["median"].items():
        print(f"median {kind}: " + " ".join(f"{k}={v:.0f}" for k, v in med.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
