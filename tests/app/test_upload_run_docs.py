"""An upload starts a run with the default settings (progress in run_progress events); /docs
and /redoc reference only same-origin assets, and those are served."""

from __future__ import annotations

import re

from fastapi.testclient import TestClient

from app.services import sample_run_params
from tests.app.conftest import N_FRAMES


def test_upload_starts_a_default_run_with_progress(client: TestClient, session_zip: bytes) -> None:
    with client.websocket_connect("/api/events") as ws:
        assert ws.receive_json()["kind"] == "hello"
        r = client.post(
            "/api/sessions/upload", files=[("files", ("rec.zip", session_zip, "application/zip"))],
            data={"name": "walk"},
        )
        assert r.status_code == 201, r.text
        up = r.json()
        run = up["run"]
        assert run is not None and run["name"] == "default" and run["session_id"] == up["session"]["id"]
        assert run["params"] == sample_run_params().model_dump(mode="json")
        assert up["session"]["run_count"] == 1
        seen: list[dict] = []
        while True:
            ev = ws.receive_json()
            if ev["run_id"] == run["id"]:
                seen.append(ev)
            if ev["kind"] in ("run_done", "run_failed"):
                break
    kinds = [e["kind"] for e in seen]
    assert kinds[0] == "run_created" and kinds[-1] == "run_done", kinds
    prog = [e["payload"] for e in seen if e["kind"] == "run_progress"]
    assert prog and prog[-1] == {"done": N_FRAMES, "total": N_FRAMES}
    got = client.get(f"/api/runs/{run['id']}").json()
    assert got["status"] == "done" and got["progress"] == 1.0
    assert client.get(f"/api/sessions/{up['session']['id']}").json()["latest_run_id"] == run["id"]


def test_upload_without_default_run_and_bad_flag(client: TestClient, session_zip: bytes) -> None:
    files = [("files", ("rec.zip", session_zip, "application/zip"))]
    r = client.post("/api/sessions/upload", files=files, data={"name": "a", "default_run": "false"})
    assert r.status_code == 201 and r.json()["run"] is None
    assert client.get(f"/api/sessions/{r.json()['session']['id']}/runs").json() == []
    r = client.post("/api/sessions/upload", files=files, data={"name": "b", "default_run": "maybe"})
    assert r.status_code == 422 and "default_run" in r.json()["detail"] and "'maybe'" in r.json()["detail"]
    assert [s["name"] for s in client.get("/api/sessions").json()] == ["a"]


ASSET = re.compile(r"""(?:src|href)\s*=\s*["']([^"']+)["']|(?:url|openapi_url|spec-url)\s*[:=]\s*["']([^"']+)["']""")


def test_api_docs_are_served_offline(client: TestClient) -> None:
    for page in ("/docs", "/redoc"):
        r = client.get(page)
        assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
        html = r.text
        assert "cdn." not in html and "googleapis" not in html and "://" not in html, page
        refs = [a or b for a, b in ASSET.findall(html)]
        assets = [u for u in refs if u.endswith((".js", ".css", ".png"))]
        assert len(assets) >= 2, (page, refs)
        for u in refs:
            assert u.startswith("/") and not u.startswith("//"), (page, u)
            got = client.get(u)
            assert got.status_code == 200, (page, u)
        csp = r.headers["content-security-policy"]
        assert "http" not in csp
    assert client.get("/openapi.json").json()["paths"]["/api/sessions/{sid}/autotune"]
