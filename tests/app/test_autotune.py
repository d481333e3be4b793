"""Auto-tune as a background job: a tiny budget on a short session (ground truth, then labels),
progress and history, cancel, apply best (preset + re-run); bad input names the field."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from app.events import Event
from app.main import create_app
from app.settings import Settings
from tests.app.conftest import upload
from tests.app.sample_subset import sample_zip

N = 40  # frames of the crowd sample the tests tune on


@pytest.fixture
def crowd(tmp_path: Path) -> Iterator[tuple[TestClient, int]]:
    with TestClient(create_app(Settings(data_dir=tmp_path / "data", samples_dir=None, workers=1))) as c:
        yield c, upload(c, sample_zip("crowd", N), name="crowd")["session"]["id"]


def _wait(c: TestClient, tid: int) -> dict:
    return c.app.state.services.wait_autotune(tid, timeout=300).model_dump(mode="json")  # type: ignore[attr-defined]


def test_autotune_gt_progress_and_apply(crowd: tuple[TestClient, int]) -> None:
    c, sid = crowd
    opts = c.get(f"/api/sessions/{sid}/autotune/options").json()
    assert opts == {"session_id": sid, "has_ground_truth": True, "labelled_runs": {}, "default_objective": "gt"}
    events: list[Event] = []
    c.app.state.services.bus.subscribe(events.append, kinds={"autotune_progress", "autotune_done"})  # type: ignore[attr-defined]
    # one job thread: the job waits behind this run (FIFO), so apply is refused while queued
    c.post(f"/api/sessions/{sid}/runs", json={})
    r = c.post(f"/api/sessions/{sid}/autotune", json={"trials": 2})
    assert r.status_code == 202, r.text
    job = r.json()
    assert (job["objective"], job["budget"], job["status"]) == ("gt", 2, "queued")
    r = c.post(f"/api/autotune/{job['id']}/apply", json={})
    assert r.status_code == 409 and "still queued" in r.json()["detail"]
    done = _wait(c, job["id"])
    assert done["status"] == "done" and done["trials_done"] == 2, done
    hist = done["history"]
    assert [h["number"] for h in hist] == [0, 1]
    values = [h["value"] for h in hist if h["state"] == "complete"]
    assert values and done["best_value"] == max(values)
    assert hist[-1]["best_so_far"] == done["best_value"]
    assert [e.payload["done"] for e in events if e.kind == "autotune_progress"] == [1, 2]
    assert events[-1].kind == "autotune_done" and events[-1].payload["status"] == "done"
    study = Path(c.app.state.settings.data_dir) / "autotune" / str(job["id"]) / "study" / "study.sqlite3"  # type: ignore[attr-defined]
    assert study.is_file()

    r = c.post(f"/api/autotune/{job['id']}/apply", json={"preset": "tuned-crowd"})
    assert r.status_code == 202, r.text
    applied = r.json()
    assert applied["preset"]["name"] == "tuned-crowd" and applied["run"]["name"] == "tuned-crowd"
    assert applied["autotune"]["applied_run_id"] == applied["run"]["id"]
    for path, v in done["best_values"].items():
        node = applied["preset"]["params"]
        for k in path.split("."):
            node = node[k]
        assert node == pytest.approx(v)
    run = c.app.state.services.wait_run(applied["run"]["id"], timeout=120)  # type: ignore[attr-defined]
    assert run.status == "done"
    assert [j["id"] for j in c.get(f"/api/sessions/{sid}/autotune").json()] == [job["id"]]
    assert hist[0]["objective_noise_share"] is not None
    # deleting the session deletes its jobs and their folders
    assert c.delete(f"/api/sessions/{sid}").status_code == 204
    assert c.get(f"/api/autotune/{job['id']}").status_code == 404 and not study.exists()


def test_autotune_labels_objective_and_cancel(crowd: tuple[TestClient, int]) -> None:
    c, sid = crowd
    rid = c.post(f"/api/sessions/{sid}/runs", json={}).json()["id"]
    c.app.state.services.wait_run(rid, timeout=120)  # type: ignore[attr-defined]
    c.put(f"/api/runs/{rid}/labels", json={"labels": {"1": "pedestrian", "2": "pedestrian", "3": "noise"}})
    assert c.get(f"/api/sessions/{sid}/autotune/options").json()["labelled_runs"] == {str(rid): 3}
    r = c.post(f"/api/sessions/{sid}/autotune", json={"objective": "labels", "trials": 2, "seed": 1})
    assert r.status_code == 202, r.text
    done = _wait(c, r.json()["id"])
    assert done["status"] == "done" and done["objective"] == "labels" and done["trials_done"] == 2, done
    assert done["best_value"] is not None
    labels_csv = Path(c.app.state.settings.data_dir) / "autotune" / str(done["id"]) / "session" / "labels.csv"  # type: ignore[attr-defined]
    assert "pedestrian" in labels_csv.read_text()

    # cancel after the first trial: the job stops, what finished stays
    svc = c.app.state.services  # type: ignore[attr-defined]
    first = threading.Event()
    svc.bus.subscribe(lambda e: first.set(), kinds={"autotune_progress"})
    job = c.post(f"/api/sessions/{sid}/autotune", json={"objective": "gt", "trials": 50}).json()
    assert first.wait(120)
    assert c.post(f"/api/autotune/{job['id']}/cancel").status_code == 200
    out = _wait(c, job["id"])
    assert out["status"] == "cancelled" and 1 <= out["trials_done"] < 50


def test_autotune_bad_input(crowd: tuple[TestClient, int], session_zip: bytes) -> None:
    c, sid = crowd
    r = c.post(f"/api/sessions/{sid}/autotune", json={"objective": "labels", "trials": 2})
    assert r.status_code == 422 and "objective 'labels'" in r.json()["detail"]
    r = c.post(f"/api/sessions/{sid}/autotune", json={"trials": 0})
    assert r.status_code == 422 and r.json()["detail"][0]["field"] == "trials"
    r = c.post(f"/api/sessions/{sid}/autotune", json={"objective": "magic"})
    assert r.status_code == 422 and r.json()["detail"][0]["field"] == "objective"
    r = c.post(f"/api/sessions/{sid}/autotune", json={"preset": "nope"})
    assert r.status_code == 404 and "preset 'nope'" in r.json()["detail"]
    assert c.post("/api/sessions/999/autotune", json={}).status_code == 404
    assert c.get("/api/autotune/77").status_code == 404
    plain = upload(c, session_zip, name="plain")["session"]["id"]  # no ground truth, no labels
    r = c.post(f"/api/sessions/{plain}/autotune", json={})
    assert r.status_code == 422 and "no ground truth" in r.json()["detail"]
    assert c.get("/api/sessions").status_code == 200 and c.get(f"/api/sessions/{sid}/autotune").json() == []
