"""Labels survive re-tuning: a re-run with changed params (new track IDs) gets the labels of the
labelled run as carried suggestions, which the user accepts or changes; the schema migration
keeps data stored by the previous schema."""

from __future__ import annotations

import math
import sqlite3
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from app.db import MIGRATIONS, Database
from app.main import create_app
from app.services.carry import LabelledRun, match_tracks
from app.settings import Settings
from tests.app.conftest import upload
from tests.app.sample_subset import sample_zip

#: detect.pats.red_min 3 on the first 60 frames of the crowd sample renumbers the tracks
#: (measured: old tracks 2, 3, 4 continue as new 3/8, 4/5/6, 7)
RETUNE = {"detect": {"pats": {"red_min": 3}}}


def _wait(c: TestClient, rid: int) -> dict:
    run = c.app.state.services.wait_run(rid, timeout=120).model_dump(mode="json")  # type: ignore[attr-defined]
    assert run["status"] == "done", run
    return run


@pytest.fixture
def crowd(tmp_path: Path) -> Iterator[tuple[TestClient, int, int]]:
    """(client, session id, id of its run with the default settings made on upload)."""
    with TestClient(create_app(Settings(data_dir=tmp_path / "data", samples_dir=None, workers=1))) as c:
        up = upload(c, sample_zip("crowd", 60), name="crowd", default_run=True)
        yield c, up["session"]["id"], _wait(c, up["run"]["id"])["id"]


def _overlap(new: list[dict], old: list[dict], radius: float = 0.5) -> float:
    at = {p["frame"]: p for p in old}
    near = sum(
        1 for p in new if p["frame"] in at and math.hypot(p["x"] - at[p["frame"]]["x"], p["y"] - at[p["frame"]]["y"]) <= radius
    )
    return near / len(new)


def test_match_tracks_known_answer() -> None:
    # source track 7 walks along x; new track 1 follows it for 6 of its 10 frames (0.6), new
    # track 2 for 4 of 10 (0.4: no label), new track 3 is 0.6 m away all along (no label)
    src = {7: [{"frame": f, "x": 0.1 * f, "y": 2.0} for f in range(20)]}
    new = {
        1: [{"frame": f, "x": 0.1 * f + (0.0 if f < 6 else 1.0), "y": 2.0} for f in range(10)],
        2: [{"frame": f, "x": 0.1 * f + (0.2 if f < 4 else 2.0), "y": 2.0} for f in range(10)],
        3: [{"frame": f, "x": 0.1 * f, "y": 2.6} for f in range(10)],
    }
    m = match_tracks(new, [LabelledRun(4, src, {7: "noise"})])
    assert set(m) == {1}
    assert (m[1].label, m[1].source_run_id, m[1].source_track_id, m[1].frames) == ("noise", 4, 7, 6)
    assert m[1].overlap == pytest.approx(0.6)
    with pytest.raises(ValueError, match="min_overlap"):
        match_tracks(new, [], min_overlap=0.0)


def test_labels_carried_to_a_rerun_with_new_ids(crowd: tuple[TestClient, int, int]) -> None:
    c, sid, rid = crowd
    old = {t["id"]: t["points"] for t in c.get(f"/api/runs/{rid}/tracks").json()["tracks"]}
    given = {1: "pedestrian", 2: "noise", 3: "pedestrian", 4: "unsure"}
    assert set(given) <= set(old)
    assert c.put(f"/api/runs/{rid}/labels", json={"labels": {str(k): v for k, v in given.items()}}).status_code == 200

    r = c.post(f"/api/sessions/{sid}/runs", json={"params": RETUNE})
    assert r.status_code == 202
    new_id = _wait(c, r.json()["id"])["id"]
    new = {t["id"]: t for t in c.get(f"/api/runs/{new_id}/tracks").json()["tracks"]}
    sugg = c.get(f"/api/runs/{new_id}/suggestions").json()
    assert sugg, "the re-run got no carried labels"
    assert all(s["status"] == "carried" and s["source_run_id"] == rid for s in sugg)
    # the IDs changed: some new track carries the label of an old track with another id
    assert any(s["track_id"] != s["source_track_id"] for s in sugg)
    for s in sugg:
        assert s["label"] == given[s["source_track_id"]]
        ov = _overlap(new[s["track_id"]]["points"], old[s["source_track_id"]])
        assert ov >= 0.5 and s["overlap"] == pytest.approx(ov)
        assert new[s["track_id"]]["label"] is None and new[s["track_id"]]["suggested"]["label"] == s["label"]
    # a new track with no suggestion follows no labelled track for half its life
    for tid, t in new.items():
        if tid not in {s["track_id"] for s in sugg}:
            assert all(_overlap(t["points"], old[o]) < 0.5 for o in given)

    n = len(sugg)
    assert c.get(f"/api/runs/{new_id}/carried").json() == {"carried": n, "pending": n, "accepted": 0, "changed": 0}
    # suggestions are not labels: metrics count only the user's labels
    m = c.get(f"/api/runs/{new_id}/metrics").json()["counts"]
    assert m["labelled"] == 0 and m["carried"]["pending"] == n

    first, *rest = sugg
    other = "unsure" if first["label"] != "unsure" else "noise"
    c.put(f"/api/runs/{new_id}/labels/{first['track_id']}", json={"label": other})
    if rest:
        r = c.post(f"/api/runs/{new_id}/suggestions/accept", json={"track_ids": [rest[0]["track_id"]]})
        assert r.status_code == 200
    counts = c.get(f"/api/runs/{new_id}/carried").json()
    assert counts == {"carried": n, "pending": n - 1 - min(1, len(rest)), "accepted": min(1, len(rest)), "changed": 1}
    labels = {lab["track_id"]: lab["label"] for lab in c.get(f"/api/runs/{new_id}/labels").json()["labels"]}
    assert labels[first["track_id"]] == other
    if rest:
        assert labels[rest[0]["track_id"]] == rest[0]["label"]
    # accepting them all takes the pending ones; a track without a pending one is refused by name
    r = c.post(f"/api/runs/{new_id}/suggestions/accept", json={"track_ids": [first["track_id"]]})
    assert r.status_code == 422 and f"[{first['track_id']}]" in r.json()["detail"]
    c.post(f"/api/runs/{new_id}/suggestions/accept", json={})
    assert c.get(f"/api/runs/{new_id}/carried").json()["pending"] == 0
    assert len(c.get(f"/api/runs/{new_id}/labels").json()["labels"]) == n
    # carrying again keeps what the user decided
    again = c.post(f"/api/runs/{new_id}/carry", json={}).json()
    assert again["counts"]["pending"] == 0 and again["source_run_ids"] == [rid]


def test_carry_bad_input_names_the_field(crowd: tuple[TestClient, int, int]) -> None:
    c, sid, rid = crowd
    r = c.post(f"/api/runs/{rid}/carry", json={"source_run_ids": [rid]})
    assert r.status_code == 422 and "source_run_ids" in r.json()["detail"]
    r = c.post(f"/api/runs/{rid}/carry", json={"source_run_ids": [999]})
    assert r.status_code == 404 and "run 999" in r.json()["detail"]
    r = c.post(f"/api/runs/{rid}/carry", json={"sources": [1]})
    assert r.status_code == 422 and r.json()["detail"][0]["field"] == "sources"


def test_migration_keeps_version_1_data(tmp_path: Path) -> None:
    path = tmp_path / "echotrack.db"
    old = Database(path, MIGRATIONS[:1])
    old.execute("INSERT INTO sessions(name, sensor, source, created_at) VALUES('s', '{}', 'api', 1.0)")
    old.execute("INSERT INTO runs(session_id, kind, params, status, created_at) VALUES(1, 'batch', '{}', 'done', 1.0)")
    old.execute("INSERT INTO labels(run_id, session_id, track_id, label, changed_at) VALUES(1, 1, 5, 'noise', 2.0)")
    old.close()
    db = Database(path)
    assert db.version == len(MIGRATIONS) == 2
    assert [tuple(r) for r in db.query("SELECT run_id, track_id, label FROM labels")] == [(1, 5, "noise")]
    db.execute(
        "INSERT INTO label_suggestions(run_id, track_id, label, source_run_id, source_track_id, overlap, created_at) "
        "VALUES(1, 2, 'noise', 1, 5, 0.8, 3.0)"
    )
    with pytest.raises(sqlite3.IntegrityError):  # one suggestion per track of a run
        db.execute(
            "INSERT INTO label_suggestions(run_id, track_id, label, source_run_id, source_track_id, overlap, created_at) "
            "VALUES(1, 2, 'unsure', 1, 5, 0.9, 3.0)"
        )
    db.close()
