"""Exports read back: the labelled dataset holds every track row with its label (carried ones
marked), tracks.csv has the label columns, the MOTChallenge text has one line per track row;
the labelled noise share is one figure (1 pedestrian, 2 noise, 1 unsure -> 2/3) everywhere."""

from __future__ import annotations

import csv
import io
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from app.main import create_app
from app.services.exports import MOT_BOX_M
from app.settings import Settings
from tests.app.conftest import upload
from tests.app.sample_subset import sample_zip

LABELS = {1: "pedestrian", 2: "noise", 3: "noise", 4: "unsure"}


def _wait(c: TestClient, rid: int) -> dict:
    run = c.app.state.services.wait_run(rid, timeout=120).model_dump(mode="json")  # type: ignore[attr-defined]
    assert run["status"] == "done", run
    return run


@pytest.fixture(scope="module")
def labelled(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[TestClient, int, dict[int, list[dict]]]]:
    """A crowd subset's default run with tracks 1-4 labelled LABELS, and its track points."""
    data = tmp_path_factory.mktemp("exports") / "data"
    with TestClient(create_app(Settings(data_dir=data, samples_dir=None, workers=1))) as c:
        up = upload(c, sample_zip("crowd", 60), name="crowd", default_run=True)
        rid = _wait(c, up["run"]["id"])["id"]
        r = c.put(f"/api/runs/{rid}/labels", json={"labels": {str(k): v for k, v in LABELS.items()}})
        assert r.status_code == 200
        pts = {t["id"]: t["points"] for t in c.get(f"/api/runs/{rid}/tracks").json()["tracks"]}
        assert len(pts) > len(LABELS)  # some tracks stay unlabelled
        yield c, rid, pts


def _rows(text: str) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(text)))


def test_labelled_dataset_has_every_row_with_its_label(labelled: tuple[TestClient, int, dict[int, list[dict]]]) -> None:
    c, rid, pts = labelled
    rows = _rows(c.get(f"/api/runs/{rid}/export.csv").text)
    assert len(rows) == sum(len(p) for p in pts.values())
    assert {(int(r["id"]), int(r["frame"])) for r in rows} == {(t, p["frame"]) for t, ps in pts.items() for p in ps}
    for r in rows:
        tid = int(r["id"])
        assert r["label"] == LABELS.get(tid, "")
        assert r["label_source"] == ("user" if tid in LABELS else "")
        if r["status"] == "coasting":
            assert r["x_1s"] == ""  # targets on confirmed rows only
    ped = _rows(c.get(f"/api/runs/{rid}/export.csv", params={"label": "pedestrian"}).text)
    assert {r["id"] for r in ped} == {"1"} and len(ped) == len(pts[1])
    un = _rows(c.get(f"/api/runs/{rid}/export.csv", params={"label": "unlabelled"}).text)
    assert {int(r["id"]) for r in un} == set(pts) - set(LABELS)
    r = c.get(f"/api/runs/{rid}/export.csv", params={"label": "walker"})
    assert r.status_code == 422 and r.json()["detail"][0]["field"] == "label"
    # the tuner reads it as a labels file (t,id,x,y,label)
    from pipeline.tune.labels import load_labels

    path = Path(c.app.state.settings.data_dir) / "labels.csv"  # type: ignore[attr-defined]
    path.write_text(c.get(f"/api/runs/{rid}/export.csv").text)
    ls = load_labels(path)
    assert ls.n_pedestrian_ids == 1 and ls.n_noise_ids == 2


def test_tracks_csv_label_column(labelled: tuple[TestClient, int, dict[int, list[dict]]]) -> None:
    c, rid, pts = labelled
    rows = _rows(c.get(f"/api/runs/{rid}/tracks.csv").text)
    assert len(rows) == sum(len(p) for p in pts.values())
    assert {int(r["id"]): r["label"] for r in rows} == {t: LABELS.get(t, "") for t in pts}


def test_carried_labels_marked_in_exports(labelled: tuple[TestClient, int, dict[int, list[dict]]]) -> None:
    c, rid, _ = labelled
    sid = c.get(f"/api/runs/{rid}").json()["session_id"]
    new = _wait(c, c.post(f"/api/sessions/{sid}/runs", json={"params": {"detect": {"pats": {"red_min": 3}}}}).json()["id"])
    sugg = {s["track_id"]: s["label"] for s in c.get(f"/api/runs/{new['id']}/suggestions").json()}
    assert sugg
    rows = _rows(c.get(f"/api/runs/{new['id']}/export.csv").text)
    for r in rows:
        tid = int(r["id"])
        assert (r["label"], r["label_source"]) == ((sugg[tid], "carried") if tid in sugg else ("", ""))


def test_mot_text(labelled: tuple[TestClient, int, dict[int, list[dict]]]) -> None:
    c, rid, pts = labelled
    r = c.get(f"/api/runs/{rid}/mot.txt")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/plain")
    lines = [ln.split(",") for ln in r.text.splitlines()]
    assert len(lines) == sum(len(p) for p in pts.values()) and all(len(ln) == 10 for ln in lines)
    frames = [int(ln[0]) for ln in lines]
    assert frames == sorted(frames) and min(frames) >= 1
    by = {(int(ln[1]), int(ln[0])): [float(v) for v in ln[2:]] for ln in lines}
    for tid, ps in pts.items():
        for p in ps:
            left, top, w, h, conf, x, y, z = by[(tid, p["frame"] + 1)]
            assert (w, h, z) == (MOT_BOX_M, MOT_BOX_M, 0.0)
            assert x == pytest.approx(p["x"], abs=1e-4) and y == pytest.approx(p["y"], abs=1e-4)
            assert left == pytest.approx(p["x"] - MOT_BOX_M / 2, abs=1e-4) and top == pytest.approx(p["y"] - MOT_BOX_M / 2, abs=1e-4)
            assert conf == (1.0 if p["status"] == "confirmed" else 0.5)
    noise = c.get(f"/api/runs/{rid}/mot.txt", params={"label": "noise"}).text.splitlines()
    assert {int(ln.split(",")[1]) for ln in noise} == {2, 3}


def test_one_labelled_noise_share(labelled: tuple[TestClient, int, dict[int, list[dict]]]) -> None:
    # 1 pedestrian, 2 noise, 1 unsure labelled: noise / (pedestrian + noise) = 2/3, unsure
    # excluded; the ground-truth figure has its own name
    c, rid, _ = labelled
    m = c.get(f"/api/runs/{rid}/metrics").json()
    counts = m["counts"]
    assert (counts["pedestrian"], counts["noise"], counts["unsure"]) == (1, 2, 1)
    assert counts["labelled_noise_share"] == pytest.approx(2 / 3)
    assert "noise_id_share" not in counts
    assert m["tracking"] is not None
    assert "noise_id_share" not in m["tracking"] and 0.0 <= m["tracking"]["gt_noise_id_share"] <= 1.0
    svc = c.app.state.services  # type: ignore[attr-defined]
    assert svc.metrics(rid).counts.labelled_noise_share == pytest.approx(2 / 3)
