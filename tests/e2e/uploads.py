"""A server of their own for the browser tests that add sessions, labels, runs and presets
(the shared ``live_server``'s other tests see its sessions unchanged: the landing page's
pre-loaded viewers depend on how many there are): `private_server` runs the app over its own
temp data dir with no sample session; `sample_zip` zips the shared sample session's frames the
way a user uploads a recording (no ground truth; `with_ground_truth` adds a ground-truth file),
`upload_session` uploads such a zip through REST (which starts the default run, as the landing
page's upload does). The sample's 40 frames with the default params give 4 tracks."""

from __future__ import annotations

import io
import zipfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from tests.e2e.conftest import LiveServer, running_app
from tests.e2e.test_dashboard import poll


@contextmanager
def private_server(root: Path) -> Iterator[LiveServer]:
    """The app on a free port over ``root`` (data dir, empty samples dir), one job worker;
    ``session_id`` / ``run_id`` are -1 (no sample session)."""
    (root / "samples").mkdir(parents=True, exist_ok=True)
    with running_app(root / "data", root / "samples", "e2e-private-uvicorn") as (url, client, app):
        yield LiveServer(url=url, session_id=-1, run_id=-1, client=client, app=app)


def with_ground_truth(data: bytes) -> bytes:
    """The zip ``data`` plus a ground_truth.csv (one walker on its first frames): a recording
    that has ground truth."""
    buf = io.BytesIO(data)
    with zipfile.ZipFile(buf, "a", zipfile.ZIP_STORED) as zf:
        rows = ["frame,t,id,x,y,vx,vy,visible"] + [f"{i},{0.25 * i},1,0.0,{1.5 + 0.25 * i},0.0,1.0,1" for i in range(4)]
        zf.writestr("ground_truth.csv", "\n".join(rows) + "\n")
    return buf.getvalue()


def sample_zip(live: LiveServer, frames: int | None = None) -> bytes:
    """A zip of the first ``frames`` (default: all) PNG frames of the sample session, as
    ``frames/000.png`` ... (no session.json, no ground truth)."""
    sid = live.session_id
    n = int(live.get(f"/api/sessions/{sid}")["frame_count"]) if frames is None else frames
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_STORED) as zf:
        for i in range(n):
            r = live.client.get(f"{live.url}/api/sessions/{sid}/frames/{i}")
            r.raise_for_status()
            zf.writestr(f"frames/{i:03d}.png", r.content)
    return buf.getvalue()


def wait_run(live: LiveServer, rid: int, timeout: float = 120.0) -> dict[str, Any]:
    """Run ``rid`` once it is done (fails on failed / cancelled or after ``timeout`` s)."""

    def done() -> dict[str, Any] | None:
        run = live.get(f"/api/runs/{rid}")
        assert run["status"] not in ("failed", "cancelled"), run
        return run if run["status"] == "done" else None

    return poll(done, timeout, f"run {rid} done")  # type: ignore[no-any-return]


def upload_session(live: LiveServer, name: str, data: bytes) -> tuple[int, int]:
    """Upload ``data`` (a zip) as session ``name`` through REST; wait for the default run the
    upload starts. Returns (session id, run id)."""
    r = live.client.post(
        f"{live.url}/api/sessions/upload", data={"name": name},
        files=[("files", (f"{name}.zip", data, "application/zip"))],
    )
    assert r.status_code == 201, r.text
    out = r.json()
    assert out["run"] is not None, out
    rid = int(out["run"]["id"])
    wait_run(live, rid)
    return int(out["session"]["id"]), rid


def track_points(live: LiveServer, rid: int) -> dict[int, list[dict[str, Any]]]:
    """Track id -> its rows (frame, x, y, status, ...) of run ``rid`` through REST."""
    tracks = live.get(f"/api/runs/{rid}/tracks", params={"points": "true"})["tracks"]
    return {int(t["id"]): list(t["points"]) for t in tracks}
