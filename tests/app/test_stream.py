"""Live frames: websocket stream, POST frames, events websocket, the folder watcher."""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from app.events import Event
from app.ingest import Ingester, is_complete_png
from app.main import create_app
from app.settings import Settings
from tests.app.conftest import upload


def _session(client: TestClient, name: str = "live") -> int:
    r = client.post("/api/sessions", json={"name": name})
    assert r.status_code == 201, r.text
    return int(r.json()["id"])


def test_websocket_stream_stores_then_processes(client: TestClient, png_frames: list[bytes]) -> None:
    sid = _session(client)
    svc = client.app.state.services  # type: ignore[attr-defined]
    seen: list[Event] = []
    lock = threading.Lock()

    def record(ev: Event) -> None:
        with lock:
            seen.append(ev)

    svc.bus.subscribe(record, kinds={"frame_stored", "frame_processed"}, session_id=sid)
    n = 10
    with client.websocket_connect(f"/api/sessions/{sid}/events") as viewer:
        hello = viewer.receive_json()
        assert hello["kind"] == "hello" and hello["payload"]["session"]["id"] == sid
        with client.websocket_connect(f"/api/sessions/{sid}/stream") as ws:
            msgs: list[dict] = []
            for i in range(n):
                ws.send_text(json.dumps({"t": 0.25 * i}))
                ws.send_bytes(png_frames[i])
            while sum(m["type"] == "processed" for m in msgs) < n:
                msgs.append(ws.receive_json())
            stored = [m for m in msgs if m["type"] == "stored"]
            processed = [m for m in msgs if m["type"] == "processed"]
            assert [m["index"] for m in stored] == list(range(n))
            assert [m["t"] for m in processed] == [0.25 * i for i in range(n)]
            assert processed[-1]["result"]["tracks"], "walkers tracked by frame 9"
            # a bad frame answers an error and keeps the socket open
            ws.send_bytes(b"not a png")
            err = ws.receive_json()
            assert err["type"] == "error" and err["status"] == 422 and "not a PNG" in err["detail"]
            ws.send_text(json.dumps({"t": 0.1}))
            ws.send_bytes(png_frames[n])
            err = ws.receive_json()
            assert err["type"] == "error" and err["status"] == 409
        kinds: list[str] = []
        while len([k for k in kinds if k == "frame_processed"]) < n:
            kinds.append(viewer.receive_json()["kind"])
        assert "frame_stored" in kinds
    # every frame was stored before it was processed
    with lock:
        order = [(e.kind, e.payload["index"]) for e in seen]
    for i in range(n):
        assert order.index(("frame_stored", i)) < order.index(("frame_processed", i))
    info = client.get(f"/api/sessions/{sid}/frames").json()
    assert info["count"] == n
    live = client.get(f"/api/sessions/{sid}").json()["live_run_id"]
    res = client.get(f"/api/runs/{live}/results").json()["frames"]
    assert [f["index"] for f in res] == list(range(n))
    assert client.get(f"/api/runs/{live}").json()["kind"] == "live"


def test_post_frames(client: TestClient, png_frames: list[bytes]) -> None:
    sid = _session(client)
    r = client.post(f"/api/sessions/{sid}/frames", content=png_frames[0], params={"wait": True})
    assert r.status_code == 201, r.text
    assert r.json()["index"] == 0 and r.json()["t"] == 0.0 and r.json()["result"]["index"] == 0
    r = client.post(f"/api/sessions/{sid}/frames", content=png_frames[1])
    assert r.json()["t"] == 0.25  # previous t + 1 / frame rate
    r = client.post(f"/api/sessions/{sid}/frames", content=png_frames[2], params={"t": 0.9})
    assert r.json()["t"] == 0.9
    r = client.post(f"/api/sessions/{sid}/frames", content=png_frames[3], params={"t": 0.9})
    assert r.status_code == 409 and "0.9" in r.json()["detail"]
    r = client.post(f"/api/sessions/{sid}/frames", content=png_frames[3][:100])
    assert r.status_code == 422
    assert client.post("/api/sessions/999/frames", content=png_frames[0]).status_code == 404
    assert client.get(f"/api/sessions/{sid}/frames").json()["times"] == [0.0, 0.25, 0.9]
    # sensor-style names give the time relative to the first named frame
    sid2 = _session(client, "named")
    for i, name in enumerate(["[2025-06-01 12-30-05-000].png", "[2025-06-01 12-30-05-250].png",
                              "[2025-06-01 12-30-06-000].png"]):
        r = client.post(f"/api/sessions/{sid2}/frames", content=png_frames[i], params={"name": name})
        assert r.status_code == 201, r.text
    assert client.get(f"/api/sessions/{sid2}/frames").json()["times"] == [0.0, 0.25, 1.0]


def test_ingest_watches_a_folder(client: TestClient, png_frames: list[bytes], tmp_path: Path) -> None:
    watch = tmp_path / "sensor"
    watch.mkdir()
    (watch / "old.png").write_bytes(png_frames[0])
    ing = Ingester(watch, "robot", client)
    assert ing.scan_once() == []  # files present at start are skipped
    names = [f"[2025-06-01 12-30-05-{ms:03d}].png" for ms in (0, 250, 500)]
    (watch / names[1]).write_bytes(png_frames[1])
    (watch / names[0]).write_bytes(png_frames[0])
    partial = watch / names[2]
    partial.write_bytes(png_frames[2][: len(png_frames[2]) // 2])  # still being written
    assert not is_complete_png(partial)
    assert ing.scan_once() == []  # sizes seen once: not yet stable
    assert ing.scan_once() == names[:2]
    partial.write_bytes(png_frames[2])
    ing.scan_once()
    assert ing.scan_once() == names[2:]
    sid = ing.session_id
    assert client.get(f"/api/sessions/{sid}").json()["name"] == "robot"
    assert client.get(f"/api/sessions/{sid}/frames").json()["times"] == [0.0, 0.25, 0.5]


def test_ingest_reports_a_truncated_png_and_keeps_going(
    client: TestClient, png_frames: list[bytes], tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """A PNG that stops growing without its end chunk is logged as an error naming it and
    skipped after ``incomplete_timeout_s`` (it used to wait forever, silently); good frames
    written before and after it are sent meanwhile."""
    watch = tmp_path / "sensor"
    watch.mkdir()
    now = [100.0]
    ing = Ingester(watch, "trunc", client, incomplete_timeout_s=5.0, clock=lambda: now[0])
    assert ing.scan_once() == []
    names = [f"[2025-06-01 12-30-05-{ms:03d}].png" for ms in (0, 250, 500)]
    (watch / names[0]).write_bytes(png_frames[0])
    (watch / names[1]).write_bytes(png_frames[1][: len(png_frames[1]) // 2])  # truncated for good
    assert ing.scan_once() == []
    now[0] += 1.0
    assert ing.scan_once() == names[:1]  # the good frame does not wait for the truncated one
    (watch / names[2]).write_bytes(png_frames[2])
    caplog.clear()
    with caplog.at_level(logging.ERROR, logger="app.ingest"):
        now[0] += 3.0  # 4 s unchanged: still given the benefit of the doubt
        assert ing.scan_once() == [] and names[1] not in ing.failed
        now[0] += 1.0  # 5 s: reported and skipped; the later frame goes out
        assert ing.scan_once() == names[2:]
        assert ing.scan_once() == []
    assert names[1] in ing.failed and "incomplete PNG" in ing.failed[names[1]]
    errors = [r.getMessage() for r in caplog.records if r.levelno == logging.ERROR]
    assert errors == [f"{names[1]} rejected: {ing.failed[names[1]]}"]
    assert f"{len(png_frames[1]) // 2} bytes without the PNG end chunk (IEND), unchanged for 5.0 s" in errors[0]
    assert client.get(f"/api/sessions/{ing.session_id}/frames").json()["times"] == [0.0, 0.5]


@pytest.mark.parametrize("kind", ["rgb", "16bit"])
def test_converted_frames_warn(client: TestClient, png_frames: list[bytes], kind: str) -> None:
    import cv2
    import numpy as np

    from pipeline.frames import decode_png

    gray = decode_png(png_frames[0], "f")
    img = cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR) if kind == "rgb" else gray.astype(np.uint16) * 257
    ok, buf = cv2.imencode(".png", img)
    assert ok
    sid = _session(client)
    r = client.post(f"/api/sessions/{sid}/frames", content=buf.tobytes())
    assert r.status_code == 201 and r.json()["warnings"]
    stored = client.get(f"/api/sessions/{sid}/frames/0").content
    assert (decode_png(stored, "s") == gray).all()


def test_global_events_socket(client: TestClient, png_frames: list[bytes]) -> None:
    with client.websocket_connect("/api/events") as ws:
        assert ws.receive_json()["kind"] == "hello"
        sid = _session(client, "watched")
        ev = ws.receive_json()
        assert ev["kind"] == "session_created" and ev["session_id"] == sid
        assert ev["payload"]["session"]["name"] == "watched"
    with pytest.raises(WebSocketDisconnect) as info:  # unknown session: closed with 4404
        with client.websocket_connect("/api/sessions/999/events") as ws:
            ws.receive_json()
    assert info.value.code == 4404


def test_ingest_recreates_its_session_when_it_is_deleted(
    client: TestClient, png_frames: list[bytes], tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """The session deleted on the server while the watcher runs: the next frame goes to a new
    session of the same name (a WARNING says so) instead of every later frame being rejected
    with "404: session N not found" for good."""
    watch = tmp_path / "sensor"
    watch.mkdir()
    ing = Ingester(watch, "robot", client)
    assert ing.scan_once() == []
    names = [f"[2025-06-01 12-30-05-{ms:03d}].png" for ms in (0, 250, 500)]
    (watch / names[0]).write_bytes(png_frames[0])
    ing.scan_once()
    assert ing.scan_once() == names[:1]
    old = ing.session_id
    assert client.delete(f"/api/sessions/{old}").status_code == 204
    for n, data in zip(names[1:], png_frames[1:3], strict=True):
        (watch / n).write_bytes(data)
    ing.scan_once()
    with caplog.at_level(logging.WARNING, logger="app.ingest"):
        assert ing.scan_once() == names[1:]
    assert ing.failed == {}
    assert ing.session_id is not None and ing.session_id != old
    warnings = [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING]
    assert len(warnings) == 1 and f"session 'robot' (id {old}) is gone on the server (session {old} not found)" in warnings[0]
    new = client.get(f"/api/sessions/{ing.session_id}").json()
    assert new["name"] == "robot" and new["frame_count"] == 2
    assert client.get(f"/api/sessions/{ing.session_id}/frames").json()["names"] == names[1:]


def test_ingest_finish_ends_the_live_run(client: TestClient, png_frames: list[bytes], tmp_path: Path) -> None:
    """Ctrl-C on ``app ingest`` left the session's live run "running" (a red "live" badge in
    the dashboard) until the server restarted; finishing ends it after its frames."""
    watch = tmp_path / "sensor"
    watch.mkdir()
    ing = Ingester(watch, "robot", client)
    assert ing.finish() is None  # nothing sent yet: nothing to end
    assert ing.scan_once() == []
    names = [f"[2025-06-01 12-30-05-{ms:03d}].png" for ms in (0, 250, 500)]
    for n, data in zip(names, png_frames, strict=False):
        (watch / n).write_bytes(data)
    ing.scan_once()
    assert ing.scan_once() == names
    rid = client.get(f"/api/sessions/{ing.session_id}").json()["live_run_id"]
    assert rid is not None
    assert ing.finish() == rid
    assert client.get(f"/api/sessions/{ing.session_id}").json()["live_run_id"] is None
    run = client.get(f"/api/runs/{rid}").json()
    assert run["status"] == "done" and run["done"] == 3, run
    assert ing.finish() is None


def test_ingest_existing_skips_frames_the_session_already_holds(
    client: TestClient, png_frames: list[bytes], tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """``--existing`` again (the watcher restarted): the frames already stored are recognised
    by name and skipped at INFO, not each logged as ``ERROR ... rejected: 409``; new ones go."""
    watch = tmp_path / "sensor"
    watch.mkdir()
    names = [f"[2025-06-01 12-30-05-{ms:03d}].png" for ms in (0, 250, 500, 750)]
    for n, data in zip(names[:3], png_frames[:3], strict=True):
        (watch / n).write_bytes(data)
    first = Ingester(watch, "catchup", client, include_existing=True)
    first.scan_once()
    assert first.scan_once() == names[:3]
    again = Ingester(watch, "catchup", client, include_existing=True)
    (watch / names[3]).write_bytes(png_frames[3])
    caplog.clear()
    with caplog.at_level(logging.INFO, logger="app.ingest"):
        again.scan_once()
        assert again.scan_once() == names[3:]
    assert again.failed == {} and again.session_id == first.session_id
    assert [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING] == []
    infos = [r.getMessage() for r in caplog.records if r.levelno == logging.INFO]
    assert len(infos) == 1 and infos[0].startswith(f"3 PNG(s) in {watch} are already stored in session 'catchup'")
    assert client.get(f"/api/sessions/{again.session_id}/frames").json()["times"] == [0.0, 0.25, 0.5, 0.75]


def test_live_run_counts_the_frames_it_received(client: TestClient, png_frames: list[bytes], session_zip: bytes) -> None:
    """A live run's total is the frames streamed to it (it grew with the stream: "done 7, total
    1" made the landing page show 700 %); live_run_id is the live run still receiving the
    stream, not a finished one that hides a newer batch run."""
    sid = _session(client, "streamed")
    for i in range(5):
        assert client.post(f"/api/sessions/{sid}/frames", content=png_frames[i], params={"wait": True}).status_code == 201
    info = client.get(f"/api/sessions/{sid}").json()
    live = info["live_run_id"]
    run = client.get(f"/api/runs/{live}").json()
    assert (run["kind"], run["status"], run["done"], run["total"], run["progress"]) == ("live", "running", 5, 5, 1.0)
    assert info["last_run_id"] == live and info["latest_run_id"] is None
    # new live params finish this live run: it is no longer "the live run of the stream"
    assert client.put(f"/api/sessions/{sid}/live", json={"params": {}}).status_code == 204
    info = client.get(f"/api/sessions/{sid}").json()
    assert info["live_run_id"] is None and info["last_run_id"] == live
    assert client.get(f"/api/runs/{live}").json()["status"] == "done"
    r = client.post(f"/api/sessions/{sid}/runs", json={})
    client.app.state.services.wait_run(r.json()["id"])  # type: ignore[attr-defined]
    info = client.get(f"/api/sessions/{sid}").json()
    assert info["live_run_id"] is None and info["latest_run_id"] == info["last_run_id"] == r.json()["id"]
    # a stored session streamed to later: its live run counts the streamed frames only
    up = upload(client, session_zip, name="stored")["session"]["id"]
    assert client.post(f"/api/sessions/{up}/frames", content=png_frames[0], params={"t": 60, "wait": True}).status_code == 201
    run = client.get(f"/api/runs/{client.get(f'/api/sessions/{up}').json()['live_run_id']}").json()
    assert (run["done"], run["total"]) == (1, 1)


@pytest.fixture
def real_server(settings: Settings) -> Iterator[str]:
    """The app under uvicorn on a free loopback port (the TestClient fakes the handshake)."""
    import socket

    import uvicorn

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = int(s.getsockname()[1])
    server = uvicorn.Server(uvicorn.Config(create_app(settings), host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 60
    while not server.started:
        assert thread.is_alive() and time.monotonic() < deadline, "uvicorn did not start"
        time.sleep(0.05)
    try:
        yield f"127.0.0.1:{port}"
    finally:
        server.should_exit = True
        thread.join(timeout=30)


def test_unknown_session_websockets_close_with_4404_on_a_real_server(real_server: str) -> None:
    """uvicorn answers a close before the accept with a bare HTTP 403; the client now sees the
    handshake accepted, then close code 4404 with the reason naming the session."""
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect

    for path in ("/api/sessions/9999/stream", "/api/sessions/9999/events", "/viser/s/9999/"):
        with connect(f"ws://{real_server}{path}", open_timeout=10) as ws:
            with pytest.raises(ConnectionClosed) as closed:
                ws.recv(timeout=10)
        assert closed.value.rcvd is not None, path
        assert (closed.value.rcvd.code, closed.value.rcvd.reason) == (4404, "session 9999 not found"), path
