"""Security: loopback by default, a token for anything else (REST, streams, events, the viser
proxy), Host / Origin checks, CORS off, security headers, no path outside the data dir, and
the viser page still working in a real browser under the CSP."""

from __future__ import annotations

import contextlib
import io
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import uvicorn
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from app.cli import main as cli_main
from app.main import create_app
from app.security import InsecureBind, TokenError, check_bind, is_loopback
from tests.app.conftest import make_zip
from tests.conftest import CHROME_ARGS, CHROMIUM
from tests.reliability.conftest import small_settings

TOKEN = "s3cret-token-for-tests-0123456789"


def test_loopback_only_without_a_token(tmp_path: Path) -> None:
    assert all(is_loopback(h) for h in ("127.0.0.1", "127.1.2.3", "::1", "[::1]", "localhost"))
    assert not any(is_loopback(h) for h in ("0.0.0.0", "::", "192.168.1.20", "10.0.0.1", "example.org"))
    assert small_settings(tmp_path).host == "127.0.0.1"  # the default
    for host in ("0.0.0.0", "::", "192.168.1.20"):
        with pytest.raises(InsecureBind, match=f"refusing to serve on {host}.*ECHOTRACK_TOKEN"):
            create_app(small_settings(tmp_path, host=host))
    # the command line: a clear message and exit status 2, nothing served
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        assert cli_main(["--host", "0.0.0.0", "--port", "0", "--data-dir", str(tmp_path / "d")]) == 2
    assert "refusing to serve on 0.0.0.0" in err.getvalue() and "ECHOTRACK_TOKEN" in err.getvalue()
    # a token (setting / env, or a file) allows it; a weak or missing one does not
    assert check_bind(small_settings(tmp_path, host="0.0.0.0", token=TOKEN)) == TOKEN
    tf = tmp_path / "token"
    tf.write_text(TOKEN + "\n")
    assert check_bind(small_settings(tmp_path, host="0.0.0.0", token_file=tf)) == TOKEN
    with pytest.raises(TokenError, match="at least 16 characters"):
        check_bind(small_settings(tmp_path, host="0.0.0.0", token="short"))
    with pytest.raises(TokenError, match="cannot be read"):
        check_bind(small_settings(tmp_path, host="0.0.0.0", token_file=tmp_path / "missing"))
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        assert cli_main(["--host", "0.0.0.0", "--port", "0", "--token-file", str(tmp_path / "missing")]) == 2
    assert "cannot be read" in err.getvalue()


@pytest.fixture
def guarded(tmp_path: Path, frames: list[bytes]) -> Iterator[tuple[TestClient, int]]:
    """An app on 0.0.0.0 with a token, holding one session (created with the token)."""
    settings = small_settings(tmp_path / "data", host="0.0.0.0", token=TOKEN)
    with TestClient(create_app(settings)) as c:
        r = c.post(
            "/api/sessions/upload", files=[("files", ("a.zip", make_zip(frames[:4]), "application/zip"))],
            data={"name": "s"}, headers={"Authorization": f"Bearer {TOKEN}"},
        )
        assert r.status_code == 201, r.text
        c.cookies.clear()
        yield c, r.json()["session"]["id"]


def test_token_on_the_rest_api(guarded: tuple[TestClient, int]) -> None:
    c, sid = guarded
    for path in ("/api/health", "/api/sessions", f"/api/sessions/{sid}/frames/0", "/openapi.json", "/docs", "/"):
        r = c.get(path)
        assert r.status_code == 401 and "access token missing" in r.json()["detail"], path
        assert r.headers["www-authenticate"].startswith("Bearer")
    assert c.post("/api/sessions", json={"name": "x"}).status_code == 401
    assert c.delete(f"/api/sessions/{sid}").status_code == 401
    assert c.get("/api/sessions", headers={"Authorization": "Bearer wrong-token-wrong-token"}).status_code == 401
    assert c.get("/api/sessions", params={"token": TOKEN[:-1]}).status_code == 401
    assert c.get("/api/sessions", headers={"Authorization": f"Bearer {TOKEN}"}).status_code == 200
    assert c.get(f"/api/sessions/{sid}", params={"token": TOKEN}).status_code == 200
    assert c.get(f"/api/sessions/{sid}").status_code == 200  # the cookie set by ?token=
    c.cookies.clear()
    # a browser opening the page with ?token= gets a cookie and a URL without the token
    r = c.get("/", params={"token": TOKEN, "session": "1"}, headers={"accept": "text/html"}, follow_redirects=False)
    assert r.status_code == 303 and r.headers["location"] == "/?session=1"
    cookie = r.headers["set-cookie"]
    assert "echotrack_token=" in cookie and "HttpOnly" in cookie and "SameSite=Strict" in cookie
    assert c.get("/").status_code == 200 and c.get("/api/sessions").status_code == 200
    assert c.get(f"/viser/s/{sid}/").status_code == 200


def ws_refused(c: TestClient, path: str, **kw: object) -> int:
    with pytest.raises(WebSocketDisconnect) as closed, c.websocket_connect(path, **kw):  # type: ignore[arg-type]
        pass
    return closed.value.code


def test_token_on_streams_events_and_the_viser_proxy(guarded: tuple[TestClient, int], frames: list[bytes]) -> None:
    c, sid = guarded
    for path in (f"/api/sessions/{sid}/stream", f"/api/sessions/{sid}/events", "/api/events", f"/viser/s/{sid}/"):
        assert ws_refused(c, path) == 4401, path
        assert ws_refused(c, f"{path}?token=nope-nope-nope-nope") == 4401, path
    with c.websocket_connect(f"/api/sessions/{sid}/stream?token={TOKEN}") as ws:
        ws.send_text('{"t": 5}')
        ws.send_bytes(frames[0])
        assert ws.receive_json()["type"] == "stored"
    with c.websocket_connect(f"/api/sessions/{sid}/events", headers={"Authorization": f"Bearer {TOKEN}"}) as ws:
        assert ws.receive_json()["kind"] == "hello"
    c.cookies.set("echotrack_token", TOKEN)
    with c.websocket_connect(f"/api/sessions/{sid}/events") as ws:  # the browser's way: the cookie
        assert ws.receive_json()["kind"] == "hello"
    # the viser proxy behind the token: the handshake gets through to the viewer's server
    with c.websocket_connect(f"/viser/s/{sid}/", subprotocols=["viser-v1.1.1"]) as ws:
        assert len(ws.receive_bytes()) > 0
    c.cookies.clear()
    assert c.post(f"/api/sessions/{sid}/frames", params={"t": 9}, content=frames[1]).status_code == 401
    assert c.get(f"/api/sessions/{sid}/frames", headers={"Authorization": f"Bearer {TOKEN}"}).json()["count"] == 5


def test_host_and_origin_checks(tmp_path: Path, frames: list[bytes]) -> None:
    """Bound to loopback (no token): requests naming another Host are refused (DNS
    rebinding), and cross-site writes / websockets are refused (CSRF, websocket hijacking)."""
    app = create_app(small_settings(tmp_path / "data"))
    with TestClient(app, base_url="http://127.0.0.1:8000", client=("127.0.0.1", 40000)) as c:
        assert c.get("/api/health").status_code == 200
        assert c.get("/api/health", headers={"host": "localhost:8000"}).status_code == 200
        assert c.get("/api/health", headers={"host": "[::1]:8000"}).status_code == 200
        r = c.get("/api/sessions", headers={"host": "evil.example:8000"})
        assert r.status_code == 403 and "Host 'evil.example:8000' is not served" in r.json()["detail"]
        r = c.post("/api/sessions", json={"name": "x"}, headers={"origin": "http://evil.example"})
        assert r.status_code == 403 and "cross-origin request from 'http://evil.example' refused" in r.json()["detail"]
        r = c.post("/api/sessions", json={"name": "x"}, headers={"origin": "null"})
        assert r.status_code == 403
        r = c.post("/api/sessions", json={"name": "mine"}, headers={"origin": "http://127.0.0.1:8000"})
        assert r.status_code == 201
        sid = r.json()["id"]
        assert ws_refused(c, f"/api/sessions/{sid}/stream", headers={"host": "127.0.0.1:8000", "origin": "http://evil.example"}) == 4403
        assert ws_refused(c, f"/viser/s/{sid}/", headers={"host": "127.0.0.1:8000", "origin": "http://evil.example"}) == 4403
        with c.websocket_connect(f"/api/sessions/{sid}/events", headers={"host": "127.0.0.1:8000", "origin": "http://127.0.0.1:8000"}) as ws:
            assert ws.receive_json()["kind"] == "hello"
        assert ws_refused(c, f"/api/sessions/{sid}/events", headers={"host": "evil.example:8000"}) == 4403
        # CORS is off: no Access-Control-Allow-Origin for anyone; a preflight gets nothing either
        r = c.get("/api/sessions", headers={"origin": "http://evil.example"})
        assert r.status_code == 200 and "access-control-allow-origin" not in r.headers
        r = c.options("/api/sessions", headers={"origin": "http://evil.example", "access-control-request-method": "DELETE"})
        assert "access-control-allow-origin" not in r.headers
        assert [s["name"] for s in c.get("/api/sessions").json()] == ["mine"]


def test_cors_only_for_listed_origins(tmp_path: Path) -> None:
    app = create_app(small_settings(tmp_path / "data", cors_origins=["http://lab.example:3000"]))
    with TestClient(app) as c:
        r = c.get("/api/health", headers={"origin": "http://lab.example:3000"})
        assert r.headers["access-control-allow-origin"] == "http://lab.example:3000"
        r = c.post("/api/sessions", json={"name": "x"}, headers={"origin": "http://lab.example:3000"})
        assert r.status_code == 201
        r = c.get("/api/health", headers={"origin": "http://evil.example"})
        assert "access-control-allow-origin" not in r.headers


def test_security_headers(tmp_path: Path, frames: list[bytes]) -> None:
    with TestClient(create_app(small_settings(tmp_path / "data"))) as c:
        sid = c.post("/api/sessions/upload", files=[("files", ("a.png", frames[0], "image/png"))], data={"name": "s"}).json()["session"]["id"]
        pages = {"/": "script-src 'self';", "/static/app.js": "script-src 'self';", f"/viser/s/{sid}/": "'wasm-unsafe-eval'",
                 "/docs": "script-src 'self' 'unsafe-inline';", "/api/health": "default-src 'none'",
                 f"/api/sessions/{sid}/frames/0": "default-src 'none'"}
        for path, csp_part in pages.items():
            r = c.get(path)
            assert r.status_code == 200, path
            h = r.headers
            assert h["x-content-type-options"] == "nosniff"
            assert h["x-frame-options"] == "SAMEORIGIN"
            assert h["referrer-policy"] == "no-referrer"
            assert "frame-ancestors 'self'" in h["content-security-policy"] and csp_part in h["content-security-policy"], path
        assert "object-src 'none'" in c.get("/").headers["content-security-policy"]
        assert "http" not in c.get("/docs").headers["content-security-policy"]  # assets served here
        assert "ws://testserver" in c.get(f"/viser/s/{sid}/").headers["content-security-policy"]
        assert c.get("/api/nope").headers["x-content-type-options"] == "nosniff"  # errors too


TRAVERSALS = [
    "/static/..%2f..%2fapp%2fmain.py", "/static/%2e%2e%2fREADME.md", "/static/../README.md",
    "/static/..%5c..%5cREADME.md", "/static/.hidden.js", "/static/%2fetc%2fpasswd",
    "/api/sessions/..%2f..%2fechotrack.db", "/api/sessions/1/frames/..%2f..%2f..%2fechotrack.db",
    "/api/sessions/1/frames/%2e%2e", "/api/presets/..%2f..%2fetc%2fpasswd", "/api/presets/../../etc/passwd",
    "/viser/s/..%2f..%2fetc/", "/api/runs/1/tracks.csv/../../echotrack.db", "/..%2f..%2fetc%2fpasswd",
    "/viser/s/1/replay.html?start=..%2f..", "/api/sessions/1/frames/0?name=../../echotrack.db",
]


def test_no_path_outside_the_data_dir(tmp_path: Path, frames: list[bytes]) -> None:
    """Traversal attempts in every path parameter: never a file from outside (the database,
    the code, /etc/passwd); ids are integers, names are data, nothing is written outside."""
    settings = small_settings(tmp_path / "data")
    with TestClient(create_app(settings)) as c:
        c.post("/api/sessions/upload", files=[("files", ("a.png", frames[0], "image/png"))], data={"name": "s"})
        for path in TRAVERSALS:
            r = c.get(path)
            ok = r.status_code in (404, 405, 422) or (path.endswith("name=../../echotrack.db") and r.status_code == 200)
            assert ok, (path, r.status_code)
            body = r.content
            assert b"SQLite format 3" not in body and b"root:x:0:0" not in body and b"create_app" not in body, path
            if path.startswith("/api/sessions/1/frames/0"):
                assert body[:8] == b"\x89PNG\r\n\x1a\n"  # the stored frame, whatever ?name= says
            r = c.put(path, json={"params": {}})
            assert r.status_code in (404, 405, 422) or path.startswith("/api/presets"), (path, r.status_code)
        names = [p["name"] for p in c.get("/api/presets").json()]
        assert all("/" not in n for n in names), names  # a preset name never holds a slash
    assert {p.name for p in tmp_path.iterdir()} == {"data"}  # nothing was written next to the data dir


# ---- a real browser --------------------------------------------------------------------------
@contextlib.contextmanager
def live_server(app: object) -> Iterator[str]:
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=0, log_level="warning"))  # type: ignore[arg-type]
    th = threading.Thread(target=server.run, daemon=True)
    th.start()
    deadline = time.monotonic() + 60
    while not server.started and time.monotonic() < deadline:
        time.sleep(0.05)
    port = server.servers[0].sockets[0].getsockname()[1]
    try:
        yield f"http://127.0.0.1:{port}"
    finally:
        server.should_exit = True
        th.join(timeout=30)


@pytest.mark.e2e
def test_viser_page_loads_under_the_csp_with_a_token(
    tmp_path: Path, frames: list[bytes], playwright_sync: Any
) -> None:
    """Headless Chromium opens the landing page and the viser client through the token flow
    (?token= once, then the cookie): no CSP violation, the viser websocket connects through the
    proxy and receives the scene."""
    settings = small_settings(tmp_path / "data", token=TOKEN)
    app = create_app(settings)
    with live_server(app) as url:
        import httpx

        r = httpx.post(f"{url}/api/sessions/upload", files=[("files", ("a.zip", make_zip(frames[:4]), "application/zip"))],
                       data={"name": "s"}, headers={"Authorization": f"Bearer {TOKEN}"}, timeout=60)
        sid = r.json()["session"]["id"]
        browser = playwright_sync.chromium.launch(
            executable_path=CHROMIUM, headless=True, args=CHROME_ARGS
        )
        try:
            page = browser.new_page()
            problems: list[str] = []
            page.on("console", lambda m: problems.append(m.text) if "Content Security Policy" in m.text or "Refused to" in m.text else None)
            frames_in: list[int] = []
            page.on("websocket", lambda ws: ws.on("framereceived", lambda payload: frames_in.append(len(payload))))
            page.add_init_script("document.addEventListener('securitypolicyviolation', e => console.log('Refused to (CSP) ' + e.violatedDirective + ' ' + e.blockedURI))")
            resp = page.goto(f"{url}/?token={TOKEN}")
            assert resp is not None and resp.ok and "?token" not in page.url
            page.wait_for_selector("#sessions")
            page.goto(f"{url}/viser/s/{sid}/")
            page.wait_for_selector("#root > *", timeout=60_000)
            deadline = time.monotonic() + 60
            # The scene (GUI + the frame image) arrives in a few batched messages: wait for
            # more than 20 kB, far above the handshake and an empty scene.
            while sum(frames_in) < 20_000 and time.monotonic() < deadline:
                page.wait_for_timeout(250)
            assert sum(frames_in) >= 20_000, f"the viser client got no scene: {frames_in}"
            assert problems == [], problems
        finally:
            browser.close()
