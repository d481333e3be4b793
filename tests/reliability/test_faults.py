"""Faults: SIGKILL in the middle of a batch run and of a stream (a real server subprocess),
clients that drop mid-frame, viewers that reconnect, a full or read-only data dir."""

from __future__ import annotations

import base64
import contextlib
import hashlib
import io
import json
import os
import signal
import socket
import struct
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import cv2
import httpx
import numpy as np
import pytest
import viser
from fastapi.testclient import TestClient
from websockets.sync.client import connect

from app.cli import main as cli_main
from app.main import create_app
from tests.app.conftest import make_zip
from tests.reliability.conftest import BIG, N_FRAMES, Crash, db_check, small_settings, wait_for
from tests.reliability.server import start_server


def test_sigkill_during_a_run_and_a_stream(crash: Crash) -> None:
    """After a SIGKILL and a restart: the DB passes integrity_check, every frame the server
    acknowledged is stored with its exact bytes (and no row lacks its file), labels are intact,
    the batch run resumes (same id) to the end and the live run is marked failed."""
    con = db_check(crash.data)  # a second connection, next to the running server (WAL)
    stored = {r["idx"]: r["nbytes"] for r in con.execute("SELECT idx, nbytes FROM frames WHERE session_id = ?", (crash.live_sid,))}
    con.close()
    assert crash.acked and set(crash.acked) <= set(stored), f"acknowledged but lost: {sorted(set(crash.acked) - set(stored))}"
    assert sorted(stored) == list(range(len(stored)))  # no holes
    frames_dir = crash.data / "sessions" / str(crash.live_sid) / "frames"
    for idx, nbytes in stored.items():  # every stored row has its complete file
        blob = (frames_dir / f"{idx}.png").read_bytes()
        assert len(blob) == nbytes
        assert cv2.imdecode(np.frombuffer(blob, np.uint8), cv2.IMREAD_UNCHANGED) is not None
        if idx in crash.acked:
            assert hashlib.sha1(blob).hexdigest() == crash.acked[idx]
    with httpx.Client(base_url=crash.srv.url, timeout=60) as h:
        assert h.get(f"/api/sessions/{crash.sa}").json()["frame_count"] == N_FRAMES
        assert h.get(f"/api/sessions/{crash.sb}").json()["frame_count"] == BIG
        assert h.get(f"/api/sessions/{crash.live_sid}").json()["frame_count"] == len(stored)
        got = {str(lab["track_id"]): lab["label"] for lab in h.get(f"/api/runs/{crash.ra}/labels").json()["labels"]}
        assert got == crash.labels
        live_runs = [r for r in h.get(f"/api/sessions/{crash.live_sid}/runs").json() if r["kind"] == "live"]
        assert [r["status"] for r in live_runs] == ["failed"] and "interrupted" in live_runs[0]["error"]
        wait_for(lambda: h.get(f"/api/runs/{crash.rb}").json()["status"] not in ("queued", "running"), timeout=120, what="resumed run b")
        run_b = h.get(f"/api/runs/{crash.rb}").json()
        assert run_b["status"] == "done" and run_b["done"] == run_b["total"] == BIG
        assert len(h.get(f"/api/runs/{crash.rb}/results", params={"start": 0, "stop": BIG}).json()["frames"]) == BIG
        # the stream goes on where it stopped
        n = len(stored)
        r = h.post(f"/api/sessions/{crash.live_sid}/frames", params={"t": 0.25 * n + 10, "wait": True}, content=crash.big[0])
        assert r.status_code == 201 and r.json()["index"] == n and r.json()["result"] is not None


def raw_ws_handshake(port: int, path: str) -> socket.socket:
    s = socket.create_connection(("127.0.0.1", port), timeout=10)
    key = base64.b64encode(os.urandom(16)).decode()
    s.sendall(
        f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
        f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n".encode()
    )
    buf = b""
    while b"\r\n\r\n" not in buf:
        buf += s.recv(4096)
    assert buf.startswith(b"HTTP/1.1 101"), buf[:200]
    return s


def half_ws_frame(payload: bytes) -> bytes:
    """The first half of one masked binary websocket frame carrying ``payload``."""
    mask = os.urandom(4)
    head = bytes([0x82, 0x80 | 127]) + struct.pack(">Q", len(payload)) + mask
    body = bytes(b ^ mask[i % 4] for i, b in enumerate(payload))
    return head + body[: len(body) // 2]


def test_client_drops_mid_frame_then_reconnects(crash: Crash, frames: list[bytes]) -> None:
    """A websocket client and an HTTP client that vanish half-way through a frame store nothing;
    on reconnect the next frame gets the next index and is processed."""
    server = crash.srv
    with httpx.Client(base_url=server.url, timeout=30) as h:
        sid = h.post("/api/sessions", json={"name": "drops"}).json()["id"]
        ok = h.post(f"/api/sessions/{sid}/frames", params={"t": 0.0, "wait": True}, content=frames[0])
        assert ok.status_code == 201 and ok.json()["index"] == 0
        # websocket: half a frame, then the TCP connection is gone
        s = raw_ws_handshake(server.port, f"/api/sessions/{sid}/stream")
        s.sendall(half_ws_frame(frames[1]))
        s.close()
        # HTTP POST: Content-Length promises the whole PNG, half arrives
        s = socket.create_connection(("127.0.0.1", server.port), timeout=10)
        s.sendall(
            f"POST /api/sessions/{sid}/frames?t=0.25 HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: image/png\r\n"
            f"Content-Length: {len(frames[1])}\r\n\r\n".encode() + frames[1][: len(frames[1]) // 2]
        )
        s.close()
        # reconnect and send the frame again, whole
        with connect(f"{server.ws}/api/sessions/{sid}/stream", max_size=None) as ws:
            ws.send(json.dumps({"t": 0.25}))
            ws.send(frames[1])
            msgs = [json.loads(ws.recv(timeout=30)) for _ in range(2)]
        assert [m["type"] for m in msgs] == ["stored", "processed"] and msgs[0]["index"] == 1
        time.sleep(0.5)  # give the aborted requests every chance to (wrongly) store something
        info = h.get(f"/api/sessions/{sid}/frames").json()
        assert info["count"] == 2 and info["times"] == [0.0, 0.25]
        assert h.get(f"/api/sessions/{sid}/frames/1").content == frames[1]


def _camera_hello() -> bytes:
    """What a viser client sends first (its camera, 1280 x 760 canvas)."""
    import msgspec.msgpack
    from viser import _messages

    cam = _messages.ViewerCameraMessage(
        wxyz=(1.0, 0.0, 0.0, 0.0), position=(0.0, 1.8, 6.0), fov=0.9, near=0.01, far=100.0,
        image_height=760, image_width=1280, look_at=(0.0, 1.8, 0.0), up_direction=(0.0, 1.0, 0.0),
    )
    return bytes(msgspec.msgpack.encode(cam.as_serializable_dict()))


CAMERA_HELLO = _camera_hello()


def test_viewer_reconnect_gets_its_view_back(crash: Crash, frames: list[bytes]) -> None:
    """The events websocket starts with a ``hello`` snapshot (the session as it is now and its
    live run), so a viewer that reconnects after missing events is current again; the viser
    websocket (proxied at /viser) sends a reconnecting client (from its first camera message)
    its whole view again."""
    server = crash.srv
    with httpx.Client(base_url=server.url, timeout=30) as h:
        sid = h.post("/api/sessions", json={"name": "watched"}).json()["id"]
        with connect(f"{server.ws}/api/sessions/{sid}/events") as ev:
            hello = json.loads(ev.recv(timeout=30))
            assert hello["kind"] == "hello" and hello["payload"]["session"]["frame_count"] == 0
        for i in range(3):  # missed while disconnected
            assert h.post(f"/api/sessions/{sid}/frames", params={"t": 0.25 * i, "wait": True}, content=frames[i]).status_code == 201
        live = h.get(f"/api/sessions/{sid}").json()["live_run_id"]
        with connect(f"{server.ws}/api/sessions/{sid}/events") as ev:
            hello = json.loads(ev.recv(timeout=30))
            assert hello["payload"]["session"]["frame_count"] == 3
            assert hello["payload"]["live_run_id"] == live == hello["run_id"]
            assert h.post(f"/api/sessions/{sid}/frames", params={"t": 1.0}, content=frames[3]).status_code == 201
            kinds = []
            while "frame_processed" not in kinds:
                kinds.append(json.loads(ev.recv(timeout=30))["kind"])
            assert "frame_stored" in kinds
        # the viser client's websocket through the proxy: a full scene on every connection
        proto = f"viser-v{viser.__version__}"
        sizes = []
        for _ in range(2):
            with connect(f"{server.ws}/viser/s/{sid}/", subprotocols=[proto], max_size=None) as vw:  # type: ignore[list-item]
                assert vw.subprotocol == proto
                vw.send(CAMERA_HELLO)  # a browser's first camera message: from then on it has a view
                got = [vw.recv(timeout=30)]  # the first message may wait for the viewer to start
                with contextlib.suppress(TimeoutError):
                    while True:  # then the rest of the initial state, until the socket is quiet
                        got.append(vw.recv(timeout=1.0))
                sizes.append(sum(len(m) for m in got))
        assert sizes[0] > 1000 and sizes[1] >= 0.5 * sizes[0], sizes


# ---- Ctrl-C ---------------------------------------------------------------------------------
def test_ctrl_c_stops_the_server_cleanly(tmp_path: Path) -> None:
    """SIGINT (Ctrl-C in the terminal of ``make run``) shuts the server down and exits 0 with
    one line, not a KeyboardInterrupt traceback through uvicorn (exit -2 before); the data dir
    is left consistent and opens again."""
    data, log = tmp_path / "data", tmp_path / "server.log"
    srv = start_server(data, log)
    assert httpx.post(f"{srv.url}/api/sessions", json={"name": "kept"}).status_code == 201
    srv.proc.send_signal(signal.SIGINT)
    assert srv.proc.wait(timeout=60) == 0
    assert srv.proc.stdout is not None
    assert srv.proc.stdout.read().strip().endswith("EchoTrack: stopped")
    srv.proc.stdout.close()
    err = log.read_text()
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err[-2000:]
    again = start_server(data, tmp_path / "again.log")
    try:
        assert [s["name"] for s in httpx.get(f"{again.url}/api/sessions").json()] == ["kept"]
    finally:
        again.stop()


# ---- disk full, read-only ------------------------------------------------------------------
def test_low_free_space_refuses_writes(tmp_path: Path, frames: list[bytes]) -> None:
    """``min_free_bytes`` (checked with statvfs before a write): below it uploads and frames
    answer 507 naming the data dir and the setting; nothing is stored, reads still work."""
    settings = small_settings(tmp_path / "data", min_free_bytes=10**18)
    with TestClient(create_app(settings)) as c:
        r = c.post("/api/sessions/upload", files=[("files", ("a.png", frames[0], "image/png"))], data={"default_run": "false", "name": "x"})
        assert r.status_code == 507 and str(settings.data_dir) in r.json()["detail"] and "min_free_bytes" in r.json()["detail"]
        sid = c.post("/api/sessions", json={"name": "live"}).json()["id"]
        r = c.post(f"/api/sessions/{sid}/frames", content=frames[0])
        assert r.status_code == 507 and "min_free_bytes" in r.json()["detail"]
        with c.websocket_connect(f"/api/sessions/{sid}/stream") as ws:
            ws.send_bytes(frames[0])
            m = ws.receive_json()
            assert m["type"] == "error" and m["status"] == 507 and str(settings.data_dir) in m["detail"]
        assert c.get(f"/api/sessions/{sid}").json()["frame_count"] == 0
        assert [s["name"] for s in c.get("/api/sessions").json()] == ["live"]


@contextlib.contextmanager
def tmpfs(path: Path, size: str) -> Iterator[Path]:
    """A real small file system (tmpfs) at ``path``; skips the test where mounting is not allowed."""
    path.mkdir(parents=True, exist_ok=True)
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({r.stderr.strip()}); the statvfs test covers the guard")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], capture_output=True)


def fill(path: Path) -> Path:
    """Fill the file system holding ``path`` to the last byte."""
    filler = path / "filler.bin"
    with open(filler, "wb", buffering=0) as fh:
        for size in (1 << 16, 512):
            with contextlib.suppress(OSError):
                while True:
                    fh.write(b"\x00" * size)
    return filler


def test_disk_full_and_read_only(tmp_path: Path, frames: list[bytes]) -> None:
    """The data dir on a real 8 MB tmpfs. Disk full (ENOSPC / SQLITE_FULL): frames and uploads
    answer 507 naming the data dir, the socket stays open, the DB stays sound, what was stored
    stays. Read-only (the frames folder re-mounted read-only under the running server, EROFS):
    503 naming the data dir. Space back / writable again: the same requests succeed. A data
    dir that is read-only from the start: ``python -m app`` exits 2 naming it."""
    with tmpfs(tmp_path / "mnt", "8m") as mnt:
        settings = small_settings(mnt / "data", cache_bytes=0)
        with TestClient(create_app(settings)) as c:
            sid = c.post("/api/sessions/upload", files=[("files", ("a.zip", make_zip(frames), "application/zip"))], data={"default_run": "false", "name": "kept"}).json()["session"]["id"]
            live = c.post("/api/sessions", json={"name": "live"}).json()["id"]
            assert c.post(f"/api/sessions/{live}/frames", params={"t": 0, "wait": True}, content=frames[0]).status_code == 201
            filler = fill(mnt)
            for i in range(1, 4):
                r = c.post(f"/api/sessions/{live}/frames", params={"t": i}, content=frames[i])
                assert r.status_code == 507, r.text
                assert str(settings.data_dir) in r.json()["detail"] and "full" in r.json()["detail"]
            r = c.post("/api/sessions/upload", files=[("files", ("b.zip", make_zip(frames), "application/zip"))], data={"default_run": "false", "name": "new"})
            assert r.status_code == 507, r.text
            with c.websocket_connect(f"/api/sessions/{live}/stream") as ws:
                ws.send_text(json.dumps({"t": 5}))
                ws.send_bytes(frames[5])
                m = ws.receive_json()
                assert m["type"] == "error" and m["status"] == 507, m
                filler.unlink()  # space again: the same socket works
                ws.send_text(json.dumps({"t": 5}))
                ws.send_bytes(frames[5])
                assert ws.receive_json()["type"] == "stored"
            assert c.get(f"/api/sessions/{sid}/frames/3").content == frames[3]
            names = [s["name"] for s in c.get("/api/sessions").json()]
            assert names == ["kept", "live"]
            assert c.get(f"/api/sessions/{live}/frames").json()["times"] == [0.0, 5.0]

            # read-only: the frames folder becomes a read-only mount under the running server
            frames_root = settings.data_dir / "sessions"
            run(["mount", "--bind", str(frames_root), str(frames_root)])
            try:
                run(["mount", "-o", "remount,bind,ro", str(frames_root)])
                r = c.post(f"/api/sessions/{live}/frames", params={"t": 6}, content=frames[6])
                assert r.status_code == 503, r.text
                assert str(settings.data_dir) in r.json()["detail"] and "not writable" in r.json()["detail"]
                r = c.post("/api/sessions/upload", files=[("files", ("c.png", frames[1], "image/png"))], data={"default_run": "false", "name": "ro"})
                assert r.status_code == 503, r.text
                assert c.get(f"/api/sessions/{sid}/frames/2").content == frames[2]  # reads still work
            finally:
                subprocess.run(["umount", str(frames_root)], capture_output=True)
            assert c.post(f"/api/sessions/{live}/frames", params={"t": 6}, content=frames[6]).status_code == 201
            assert [s["name"] for s in c.get("/api/sessions").json()] == ["kept", "live"]
        con = db_check(settings.data_dir)
        n = con.execute("SELECT COUNT(*) FROM frames WHERE session_id = ?", (live,)).fetchone()[0]
        assert n == 3
        con.close()
    # a data dir that is read-only from the start: the server refuses to start, naming it
    ro = tmp_path / "ro"
    ro.mkdir()
    run(["mount", "-t", "tmpfs", "-o", "size=1m,ro", "tmpfs", str(ro)])
    try:
        err = io.StringIO()
        with contextlib.redirect_stderr(err):
            assert cli_main(["--data-dir", str(ro / "data"), "--port", "0"]) == 2
        assert f"data dir {ro / 'data'} is not usable: Read-only file system" in err.getvalue()
    finally:
        subprocess.run(["umount", "-l", str(ro)], capture_output=True)


def run(cmd: list[str]) -> None:
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 0, f"{cmd}: {r.stderr}"
