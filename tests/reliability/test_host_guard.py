"""The Host (DNS-rebinding) guard runs for in-process callers too: Starlette's TestClient (client
name ``testclient``, Host ``testserver``) gets no pass. The other tests serve ``testserver``
because their settings list it in ``allowed_hosts`` (tests/app/conftest.py)."""

from __future__ import annotations

from pathlib import Path

from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from app.main import create_app
from tests.reliability.conftest import small_settings


def _ws_close_code(c: TestClient, path: str, headers: dict[str, str] | None = None) -> int | None:
    try:
        with c.websocket_connect(path, headers=dict(headers or {})) as ws:
            ws.receive_json()
    except WebSocketDisconnect as exc:
        return exc.code
    return None


def test_testclient_host_is_refused_unless_allowed(tmp_path: Path) -> None:
    """Bound to loopback with no ``allowed_hosts``: the TestClient's default Host
    ``testserver`` is not a loopback name, so every request and websocket is refused (403 /
    4403) naming the Host; loopback Hosts are served."""
    app = create_app(small_settings(tmp_path / "data", allowed_hosts=[]))
    with TestClient(app) as c:
        r = c.get("/api/health")
        assert r.status_code == 403 and "Host 'testserver' is not served" in r.json()["detail"]
        assert c.post("/api/sessions", json={"name": "x"}).status_code == 403
        assert _ws_close_code(c, "/api/events") == 4403
        assert c.get("/api/health", headers={"host": "127.0.0.1:8000"}).status_code == 200
        assert c.get("/api/health", headers={"host": "localhost"}).status_code == 200
        assert c.get("/api/sessions", headers={"host": "127.0.0.1"}).json() == []  # nothing was made


def test_allowed_host_is_served_and_a_bad_host_still_refused(tmp_path: Path) -> None:
    """With ``allowed_hosts=["testserver"]`` the TestClient is served, and a rebinding Host
    (an attacker's name resolving to 127.0.0.1) is still refused, for HTTP and websockets."""
    app = create_app(small_settings(tmp_path / "data", allowed_hosts=["testserver"]))
    with TestClient(app) as c:
        assert c.get("/api/health").status_code == 200
        sid = c.post("/api/sessions", json={"name": "mine"}).json()["id"]
        for host in ("evil.example", "evil.example:8000", "testserver.evil.example", "[::2]:80"):
            r = c.get(f"/api/sessions/{sid}", headers={"host": host})
            assert r.status_code == 403 and f"Host {host!r} is not served" in r.json()["detail"], host
            assert c.delete(f"/api/sessions/{sid}", headers={"host": host}).status_code == 403
        assert _ws_close_code(c, f"/api/sessions/{sid}/events", headers={"host": "evil.example"}) == 4403
        assert [s["name"] for s in c.get("/api/sessions").json()] == ["mine"]  # the DELETEs did nothing
