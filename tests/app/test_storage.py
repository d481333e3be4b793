"""Database migrations, the event bus, sample sessions and start-up recovery."""

from __future__ import annotations

import csv
import io
import json
import sqlite3
import threading
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from app.db import MIGRATIONS, Database
from app.events import Event, EventBus
from app.main import create_app
from app.services import Services, sample_run_fingerprint
from app.settings import Settings
from pipeline.config import SensorConfig
from tests.app.conftest import N_FRAMES, TESTCLIENT_HOSTS


def one(db: Database, sql: str) -> object:
    row = db.query_one(sql)
    assert row is not None
    return row[0]


def test_migrations_from_empty_and_reopen(tmp_path: Path) -> None:
    path = tmp_path / "x.db"
    db = Database(path)
    assert db.version == len(MIGRATIONS)
    assert one(db, "PRAGMA journal_mode") == "wal"
    assert one(db, "PRAGMA foreign_keys") == 1
    tables = {r["name"] for r in db.query("SELECT name FROM sqlite_master WHERE type='table'")}
    assert {"sessions", "frames", "runs", "run_frames", "labels", "presets", "ground_truth", "meta"} <= tables
    db.execute("INSERT INTO meta(key, value) VALUES('k', 'v')")
    db.close()
    db = Database(path)  # re-open: nothing re-applied, data kept
    assert db.version == len(MIGRATIONS)
    assert one(db, "SELECT value FROM meta WHERE key='k'") == "v"
    # a later migration is applied on open, atomically with its version bump
    db.close()
    db = Database(path, migrations=(*MIGRATIONS, "CREATE TABLE extra (a INTEGER);"))
    assert db.version == len(MIGRATIONS) + 1
    db.close()
    with pytest.raises(RuntimeError, match="newer"):
        Database(path)
    # a failing migration leaves the version unchanged
    path2 = tmp_path / "y.db"
    Database(path2).close()
    with pytest.raises(sqlite3.Error):
        Database(path2, migrations=(*MIGRATIONS, "CREATE TABLE t (a); CREATE TABLE t (a);"))
    assert Database(path2).version == len(MIGRATIONS)


def test_foreign_keys_cascade(tmp_path: Path) -> None:
    db = Database(tmp_path / "x.db")
    db.execute("INSERT INTO sessions(name, sensor, source, created_at) VALUES('s', '{}', 'api', 0)")
    db.execute("INSERT INTO runs(session_id, kind, params, status, created_at) VALUES(1, 'batch', '{}', 'done', 0)")
    with pytest.raises(sqlite3.IntegrityError):
        db.execute("INSERT INTO runs(session_id, kind, params, status, created_at) VALUES(9, 'batch', '{}', 'done', 0)")
    db.execute("DELETE FROM sessions WHERE id = 1")
    assert one(db, "SELECT COUNT(*) FROM runs") == 0


def test_event_bus_filters_and_isolates_errors() -> None:
    bus = EventBus()
    got: list[Event] = []

    def boom(_: Event) -> None:
        raise RuntimeError("viewer bug")

    bus.subscribe(boom)
    sub = bus.subscribe(got.append, kinds={"run_done"}, session_id=2)
    bus.emit("run_done", session_id=1)
    bus.emit("run_progress", session_id=2)
    ev = bus.emit("run_done", session_id=2, run_id=5, total=3)
    assert got == [ev] and ev.payload == {"total": 3} and ev.to_json()["run_id"] == 5
    sub.close()
    bus.emit("run_done", session_id=2)
    assert len(got) == 1
    # concurrent publishers
    n = []
    lock = threading.Lock()

    def count(_: Event) -> None:
        with lock:
            n.append(1)

    bus.subscribe(count)
    threads = [threading.Thread(target=lambda: [bus.emit("x") for _ in range(200)]) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(n) == 800


def _sample_dir(root: Path, frames: list[bytes]) -> Path:
    folder = root / "corridor"
    (folder / "frames").mkdir(parents=True)
    for i, data in enumerate(frames):
        (folder / "frames" / f"[2025-06-01 12-30-{5 + i // 4:02d}-{(i % 4) * 250:03d}].png").write_bytes(data)
    (folder / "session.json").write_text(json.dumps({"sensor": SensorConfig.model_validate({}).model_dump(mode="json")}))
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["frame", "t", "id", "x", "y", "vx", "vy", "visible"])
    # walker 1 of the synthetic frames (app.bench.synthetic_frames), via pixel centres
    s = SensorConfig.model_validate({})
    for i in range(len(frames)):
        col = (40 + 25 * i) % (s.width + 200) - 100
        x = s.fov_x[0] + (col + 0.5) * s.pixel_size
        y = s.fov_y[0] + (0.43 * s.height + 0.5) * s.pixel_size
        w.writerow([i, 0.25 * i, 1, x, y, 1.0, 0.0, 1])
    (folder / "ground_truth.csv").write_text(buf.getvalue())
    return root


def test_samples_registered_once_with_default_run(tmp_path: Path, png_frames: list[bytes]) -> None:
    samples = _sample_dir(tmp_path / "samples", png_frames)
    settings = Settings(data_dir=tmp_path / "data", samples_dir=samples, workers=1, allowed_hosts=TESTCLIENT_HOSTS)
    with TestClient(create_app(settings)) as c:
        svc: Services = c.app.state.services  # type: ignore[attr-defined]
        sessions = c.get("/api/sessions").json()
        assert [(s["name"], s["source"], s["frame_count"]) for s in sessions] == [
            ("corridor", "sample:corridor", N_FRAMES)
        ]
        sid = sessions[0]["id"]
        assert sessions[0]["has_ground_truth"]
        assert c.get(f"/api/sessions/{sid}/frames").json()["times"][:5] == [0.0, 0.25, 0.5, 0.75, 1.0]
        runs = c.get(f"/api/sessions/{sid}/runs").json()
        assert len(runs) == 1 and runs[0]["name"] == "default"
        run = svc.wait_run(runs[0]["id"])
        assert run.status == "done"
        m = c.get(f"/api/runs/{run.id}/metrics").json()
        assert m["tracking"] is not None, m["tracking_note"]
        # walker 1 is tracked from its confirmation (frame 6) on; walker 2 is not in this GT
        assert m["tracking"]["n_gt_ids"] == 1 and m["tracking"]["num_matches"] >= 8
        # the dashboard scores by the rules of `evaluate-tracking` on the run's tracks.csv
        from pipeline.metrics.tracking import evaluate_files

        exported = tmp_path / "run-tracks.csv"
        exported.write_text(c.get(f"/api/runs/{run.id}/tracks.csv").text)
        cli = evaluate_files(exported, samples / "corridor" / "ground_truth.csv").as_dict()
        for key in ("mota", "idf1", "id_switches", "num_matches", "num_false_positives", "num_misses"):
            assert m["tracking"][key] == pytest.approx(cli[key]), key
        # part of walker 1's path is outside the image: those rows are don't-care
        unclipped = evaluate_files(exported, samples / "corridor" / "ground_truth.csv", clip_fov=False)
        assert unclipped.as_dict()["num_misses"] > cli["num_misses"]
        # the frames are in the data dir under numeric names
        assert (settings.data_dir / "sessions" / str(sid) / "frames" / "0.png").is_file()
    with TestClient(create_app(settings)) as c:
        assert len(c.get("/api/sessions").json()) == 1  # not registered twice
        assert len(c.get(f"/api/sessions/{sid}/runs").json()) == 1  # no second default run
        svc = c.app.state.services  # type: ignore[attr-defined]
        # a data directory from an older version: its default run was made with other
        # settings or another model (a different fingerprint)
        svc.store.set_meta("sample-run:corridor", "made by an older version")
    with TestClient(create_app(settings)) as c:
        svc = c.app.state.services  # type: ignore[attr-defined]
        runs = c.get(f"/api/sessions/{sid}/runs").json()
        assert [r["name"] for r in runs] == ["default", "default"]  # the old run is kept
        assert svc.wait_run(runs[-1]["id"]).status == "done"
        assert svc.store.get_meta("sample-run:corridor") == sample_run_fingerprint()
    with TestClient(create_app(settings)) as c:
        runs = c.get(f"/api/sessions/{sid}/runs").json()
        assert len(runs) == 2  # up to date: no third
        # the newest default run failed (an error while it ran): one new attempt per start
        c.app.state.services.store.update_run(runs[-1]["id"], status="failed", error="RuntimeError: boom")  # type: ignore[attr-defined]
    with TestClient(create_app(settings)) as c:
        svc = c.app.state.services  # type: ignore[attr-defined]
        runs = c.get(f"/api/sessions/{sid}/runs").json()
        assert [r["status"] for r in runs][:2] == ["done", "failed"] and len(runs) == 3
        assert svc.wait_run(runs[-1]["id"]).status == "done"
    with TestClient(create_app(settings)) as c:
        assert len(c.get(f"/api/sessions/{sid}/runs").json()) == 3  # done: no fourth
        assert c.delete(f"/api/sessions/{sid}").status_code == 204
        # ... even when its default run would be out of date
        c.app.state.services.store.set_meta("sample-run:corridor", "stale")  # type: ignore[attr-defined]
    with TestClient(create_app(settings)) as c:
        assert c.get("/api/sessions").json() == []  # a deleted sample stays deleted


def test_interrupted_runs_resume_on_start(settings: Settings, png_frames: list[bytes]) -> None:
    from app.services import UploadFile

    svc = Services.open(settings)
    sid = svc.import_upload("s", [UploadFile(f"{i}.png", d) for i, d in enumerate(png_frames)]).session.id
    batch = svc.store.create_run(sid, "batch", '{"detect": {"pats": {"red_min": 6}}}', 10, None, status="running")
    svc.store.add_run_frames(batch, [(0, 0.0, "{}")], done=1)  # partial results of the dead run
    live = svc.store.create_run(sid, "live", "{}", 10, "live", status="running")
    svc.store.db.close()  # as if the process died: no clean shutdown
    with TestClient(create_app(settings)) as c:
        s2: Services = c.app.state.services  # type: ignore[attr-defined]
        run = s2.wait_run(batch)
        assert run.status == "done" and run.done == N_FRAMES and run.params["detect"]["pats"]["red_min"] == 6
        assert len(c.get(f"/api/runs/{batch}/results").json()["frames"]) == N_FRAMES
        lr = c.get(f"/api/runs/{live}").json()
        assert lr["status"] == "failed" and "interrupted" in lr["error"]


def test_incomplete_sample_waits(tmp_path: Path, png_frames: list[bytes]) -> None:
    samples = _sample_dir(tmp_path / "samples", png_frames)
    (samples / "corridor" / "session.json").write_text(json.dumps({"frames": N_FRAMES + 5}))
    settings = Settings(data_dir=tmp_path / "data", samples_dir=samples, workers=1, allowed_hosts=TESTCLIENT_HOSTS)
    with TestClient(create_app(settings)) as c:
        assert c.get("/api/sessions").json() == []
