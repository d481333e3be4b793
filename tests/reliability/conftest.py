"""Fixtures of the reliability tests: small limits on a temp data dir, a seeded session with a
finished run and labels ("what is already stored"), and a snapshot to prove nothing was lost."""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import sqlite3
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest
from fastapi.testclient import TestClient
from websockets.sync.client import connect

from app.bench import synthetic_frames
from app.main import create_app
from app.settings import Settings
from pipeline.config import SensorConfig
from tests.app.conftest import TESTCLIENT_HOSTS, make_zip, run_and_wait, upload
from tests.reliability.server import ServerProc, start_server

N_FRAMES = 12


@pytest.fixture(scope="session")
def frames() -> list[bytes]:
    """12 PNG frames of the default sensor (600 x 350) with two walkers."""
    return synthetic_frames(N_FRAMES, SensorConfig.model_validate({}), seed=5)


def small_settings(data_dir: Path, **over: object) -> Settings:
    """Settings with small limits (each test can tighten one more)."""
    base: dict[str, object] = dict(
        data_dir=data_dir, samples_dir=None, workers=1,
        max_upload_bytes=4 * 1024 * 1024, max_frame_bytes=512 * 1024, max_frames_per_session=40,
        max_pixels=600 * 350, max_zip_members=50, max_zip_uncompressed_bytes=8 * 1024 * 1024,
        min_free_bytes=0, allowed_hosts=TESTCLIENT_HOSTS,
    )
    base.update(over)
    return Settings(**base)  # type: ignore[arg-type]


@dataclass
class Seeded:
    """A client on an app that already holds one session with a finished run and labels."""

    client: TestClient
    settings: Settings
    sid: int
    rid: int
    labels: dict[int, str]


def snapshot(data_dir: Path) -> dict[str, object]:
    """What is stored: every file's digest under the data dir (DB aside) and the DB's rows."""
    files = {
        str(p.relative_to(data_dir)): hashlib.sha1(p.read_bytes()).hexdigest()
        for p in sorted(data_dir.rglob("*"))
        if p.is_file() and not p.name.startswith("echotrack.db")
    }
    con = sqlite3.connect(f"file:{data_dir / 'echotrack.db'}?mode=ro", uri=True)
    try:
        rows = {
            table: con.execute(f"SELECT COUNT(*) FROM {table}").fetchone()[0]
            for table in ("sessions", "frames", "runs", "labels", "ground_truth")
        }
        rows["batch_results"] = con.execute(
            "SELECT COUNT(*) FROM run_frames JOIN runs ON runs.id = run_frames.run_id WHERE runs.kind = 'batch'"
        ).fetchone()[0]
        integrity = con.execute("PRAGMA integrity_check").fetchone()[0]
    finally:
        con.close()
    return {"files": files, "rows": rows, "integrity": integrity}


@pytest.fixture(scope="module")
def seeded(tmp_path_factory: pytest.TempPathFactory, frames: list[bytes]) -> Iterator[Seeded]:
    """One app per test module (tests use their own session names and snapshot first)."""
    settings = small_settings(tmp_path_factory.mktemp("seeded") / "data")
    with TestClient(create_app(settings)) as c:
        sid = upload(c, make_zip(frames), name="kept")["session"]["id"]
        rid = run_and_wait(c, sid)["id"]
        tracks = [t["id"] for t in c.get(f"/api/runs/{rid}/tracks").json()["tracks"]]
        assert tracks, "the seeded run should have tracks"
        labels = {tracks[0]: "pedestrian"}
        assert c.put(f"/api/runs/{rid}/labels", json={"labels": labels}).status_code == 200
        yield Seeded(c, settings, sid, rid, labels)


def assert_nothing_lost(s: Seeded, before: dict[str, object]) -> None:
    """The stored files and rows are exactly as before, the DB is sound, the API still serves."""
    after = snapshot(s.settings.data_dir)
    assert after["integrity"] == "ok"
    assert after == before
    c = s.client
    assert c.get(f"/api/sessions/{s.sid}").json()["frame_count"] == N_FRAMES
    got = {lab["track_id"]: lab["label"] for lab in c.get(f"/api/runs/{s.rid}/labels").json()["labels"]}
    assert got == s.labels


# ---- a real server, killed with SIGKILL and started again -------------------------------
BIG = 40  # frames of the session whose batch run gets killed


def db_check(data_dir: Path) -> sqlite3.Connection:
    con = sqlite3.connect(data_dir / "echotrack.db")
    con.row_factory = sqlite3.Row
    assert con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    assert con.execute("PRAGMA foreign_key_check").fetchall() == []
    return con


def wait_for(pred, timeout: float = 60.0, what: str = "condition") -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


@dataclass
class Crash:
    """What the client saw before the SIGKILL, and the server started again on the same dir."""

    srv: ServerProc
    data: Path
    sa: int
    ra: int
    sb: int
    rb: int
    live_sid: int
    labels: dict[str, str]
    acked: dict[int, str]  # frame index -> sha1 of the bytes the server acknowledged
    big: list[bytes]


#: the frame the batch run's source is held at until the kill (see `crash`)
HELD_FRAME = BIG // 2


def hold_frame(path: Path) -> bytes:
    """Replace a stored frame file by a named pipe (FIFO) that nobody writes to: whoever reads
    the frame blocks there, in the real read path, until the pipe is opened for writing or
    the reader dies. Returns the file's bytes, for `release_frame`."""
    data = path.read_bytes()
    path.unlink()
    os.mkfifo(path)
    return data


def release_frame(path: Path, data: bytes) -> None:
    """Put the frame file held by `hold_frame` back, byte for byte."""
    if path.is_fifo():
        path.unlink()
        path.write_bytes(data)


@pytest.fixture(scope="session")
def crash(tmp_path_factory: pytest.TempPathFactory, frames: list[bytes]) -> Iterator[Crash]:
    """Kill -9 the server in the middle of a batch run and of a stream, then start it again on
    the same data dir (the restarted server also serves the connection and load tests).

    The kill lands mid-run whatever the machine's speed. The batch run's source is held at a
    known frame: frame ``HELD_FRAME``'s file of the big session is a named pipe nobody writes
    to, so reading the session's frames blocks there and the run stays ``running`` (the first
    server runs without a frame cache, so the run reads the stored files, as after a restart).
    The stream is killed once 10 frames are acknowledged, its client still sending. The file
    is put back before the restart, and the resumed run reads all frames."""
    tmp = tmp_path_factory.mktemp("crash")
    data, log = tmp / "data", tmp / "server.log"
    big = synthetic_frames(BIG, SensorConfig.model_validate({}), seed=11)
    srv = start_server(data, log, env={"ECHOTRACK_CACHE_BYTES": "0"})
    held: Path | None = None
    held_bytes = b""
    try:
        with httpx.Client(base_url=srv.url, timeout=60) as h:
            up = h.post("/api/sessions/upload", files=[("files", ("a.zip", make_zip(frames), "application/zip"))], data={"default_run": "false", "name": "labelled"})
            sa = up.json()["session"]["id"]
            ra = h.post(f"/api/sessions/{sa}/runs", json={}).json()["id"]
            wait_for(lambda: h.get(f"/api/runs/{ra}").json()["status"] == "done", what="run a")
            tids = [t["id"] for t in h.get(f"/api/runs/{ra}/tracks").json()["tracks"]]
            labels = {str(tids[0]): "pedestrian", str(tids[-1]): "noise"} if len(tids) > 1 else {str(tids[0]): "noise"}
            assert h.put(f"/api/runs/{ra}/labels", json={"labels": labels}).status_code == 200
            up = h.post("/api/sessions/upload", files=[("files", ("b.zip", make_zip(big), "application/zip"))], data={"default_run": "false", "name": "big"})
            sb = up.json()["session"]["id"]
            held = data / "sessions" / str(sb) / "frames" / f"{HELD_FRAME}.png"
            held_bytes = hold_frame(held)
            assert held_bytes == big[HELD_FRAME]  # the store keeps the uploaded bytes
            live_sid = h.post("/api/sessions", json={"name": "live"}).json()["id"]
            rb = h.post(f"/api/sessions/{sb}/runs", json={}).json()["id"]

            acked: dict[int, str] = {}
            sent: list[str] = []
            stop = threading.Event()

            def stream() -> None:
                with connect(f"{srv.ws}/api/sessions/{live_sid}/stream", max_size=None) as ws:
                    def reader() -> None:
                        with contextlib.suppress(Exception):
                            while True:
                                m = json.loads(ws.recv())
                                if m["type"] == "stored":
                                    acked[m["index"]] = sent[m["index"]]
                    threading.Thread(target=reader, daemon=True).start()
                    with contextlib.suppress(Exception):
                        i = 0
                        while not stop.is_set():
                            payload = big[i % BIG]
                            sent.append(hashlib.sha1(payload).hexdigest())
                            ws.send(json.dumps({"t": 0.25 * i}))
                            ws.send(payload)
                            i += 1
                            time.sleep(0.02)

            th = threading.Thread(target=stream, daemon=True)
            th.start()
            wait_for(lambda: h.get(f"/api/runs/{rb}").json()["status"] == "running" and len(acked) >= 10, what="run b running + 10 frames acknowledged")
            run_b = h.get(f"/api/runs/{rb}").json()
            assert run_b["status"] == "running" and run_b["done"] < BIG, run_b  # held: cannot finish
            srv.kill9()
            stop.set()
            th.join(timeout=10)
    finally:
        if srv.proc.poll() is None:  # a failure above: the held run would stall a clean stop
            srv.kill9()
        srv.stop()
        if held is not None:
            release_frame(held, held_bytes)
    state = Crash(srv, data, sa, ra, sb, rb, live_sid, labels, dict(acked), big)
    state.srv = start_server(data, log)
    yield state
    state.srv.stop()
    db_check(data).close()
