"""Fixtures of the app tests: small generated sessions, settings on a temp data dir, the app."""

from __future__ import annotations

import io
import zipfile
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from app.bench import synthetic_frames
from app.main import create_app
from app.settings import Settings
from pipeline.config import SensorConfig

N_FRAMES = 20


@pytest.fixture(scope="session")
def png_frames() -> list[bytes]:
    """20 PNG frames of the default sensor with two walkers (tracks 1 and 2 from frame 6)."""
    return synthetic_frames(N_FRAMES, SensorConfig.model_validate({}), seed=3)


def make_zip(frames: list[bytes], extra: dict[str, bytes] | None = None, folder: str = "rec/") -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for i, data in enumerate(frames):
            zf.writestr(f"{folder}frame{i}.png", data)
        for name, data in (extra or {}).items():
            zf.writestr(name, data)
    return buf.getvalue()


@pytest.fixture
def session_zip(png_frames: list[bytes]) -> bytes:
    return make_zip(png_frames)


@pytest.fixture
def settings(tmp_path: Path) -> Settings:
    return Settings(data_dir=tmp_path / "data", samples_dir=None, workers=1)


@pytest.fixture
def client(settings: Settings) -> Iterator[TestClient]:
    with TestClient(create_app(settings)) as c:
        yield c


def upload(
    client: TestClient, data: bytes, name: str = "rec", filename: str = "rec.zip", default_run: bool = False
) -> dict:
    """Upload a zip; ``default_run`` false (the API's default is true) keeps a test's runs its own."""
    r = client.post(
        "/api/sessions/upload",
        files=[("files", (filename, data, "application/zip"))],
        data={"name": name, "default_run": "true" if default_run else "false"},
    )
    assert r.status_code == 201, r.text
    return r.json()


def run_and_wait(client: TestClient, sid: int, params: dict | None = None) -> dict:
    r = client.post(f"/api/sessions/{sid}/runs", json={"params": params} if params else {})
    assert r.status_code == 202, r.text
    rid = r.json()["id"]
    run = client.app.state.services.wait_run(rid, timeout=60).model_dump(mode="json")  # type: ignore[attr-defined]
    assert run["status"] == "done", run
    return run
