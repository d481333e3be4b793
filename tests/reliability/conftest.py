"""Fixtures of the reliability tests: small limits on a temp data dir, a seeded session with a
finished run and labels ("what is already stored"), and a snapshot to prove nothing was lost."""

from __future__ import annotations

import hashlib
import sqlite3
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from app.bench import synthetic_frames
from app.main import create_app
from app.settings import Settings
from pipeline.config import SensorConfig
from tests.app.conftest import make_zip, run_and_wait, upload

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
        min_free_bytes=0,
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
            for table in ("sessions", "frames", "runs", "run_frames", "labels", "ground_truth")
        }
        integrity = con.execute("PRAGMA integrity_check").fetchone()[0]
    finally:
        con.close()
    return {"files": files, "rows": rows, "integrity": integrity}


@pytest.fixture
def seeded(tmp_path: Path, frames: list[bytes]) -> Iterator[Seeded]:
    settings = small_settings(tmp_path / "data")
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
