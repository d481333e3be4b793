"""The REST API against a real SQLite file and the real pipeline."""

from __future__ import annotations

import csv
import io
from pathlib import Path

from fastapi.testclient import TestClient

from app.main import create_app
from app.settings import Settings
from tests.app.conftest import N_FRAMES, make_zip, run_and_wait, upload


def test_health(client: TestClient) -> None:
    r = client.get("/api/health")
    assert r.status_code == 200
    assert r.json()["status"] == "ok" and r.json()["version"]


def test_upload_run_label_restart(settings: Settings, session_zip: bytes) -> None:
    with TestClient(create_app(settings)) as c:
        up = upload(c, session_zip, name="hall")
        sid = up["session"]["id"]
        assert up["session"]["frame_count"] == N_FRAMES
        assert c.get(f"/api/sessions/{sid}/frames").json()["times"][:3] == [0.0, 0.25, 0.5]
        png = c.get(f"/api/sessions/{sid}/frames/3")
        assert png.status_code == 200 and png.headers["content-type"] == "image/png"
        assert png.content[:8] == b"\x89PNG\r\n\x1a\n"

        run = run_and_wait(c, sid)
        assert run["done"] == run["total"] == N_FRAMES and run["progress"] == 1.0
        assert run["timings"]["fps"] > 0
        rid = run["id"]
        res = c.get(f"/api/runs/{rid}/results", params={"start": 5, "stop": 8}).json()
        assert [f["index"] for f in res["frames"]] == [5, 6, 7]
        tracks = c.get(f"/api/runs/{rid}/tracks").json()["tracks"]
        ids = [t["id"] for t in tracks]
        assert ids == [1, 2]
        assert c.put(f"/api/runs/{rid}/labels/1", json={"label": "noise"}).status_code == 200
        r = c.put(f"/api/runs/{rid}/labels", json={"labels": {"1": "pedestrian", "2": "unsure"}})
        assert r.status_code == 200
        assert {lab["track_id"]: lab["label"] for lab in r.json()["labels"]} == {1: "pedestrian", 2: "unsure"}
        # a second run with other params is kept next to the first
        run2 = run_and_wait(c, sid, {"detect": {"pats": {"red_min": 6}}})
        assert run2["params"]["detect"]["pats"]["red_min"] == 6
        csv_before = c.get(f"/api/runs/{rid}/tracks.csv").text

    # restart on the same data dir: everything is still there
    with TestClient(create_app(settings)) as c:
        sessions = c.get("/api/sessions").json()
        assert [s["name"] for s in sessions] == ["hall"]
        assert sessions[0]["frame_count"] == N_FRAMES and sessions[0]["run_count"] == 2
        runs = c.get(f"/api/sessions/{sid}/runs").json()
        assert [r["id"] for r in runs] == [rid, run2["id"]]
        assert all(r["status"] == "done" for r in runs)
        labels = c.get(f"/api/runs/{rid}/labels", params={"history": True}).json()
        assert {lab["track_id"]: lab["label"] for lab in labels["labels"]} == {1: "pedestrian", 2: "unsure"}
        assert [h["label"] for h in labels["history"]] == ["noise", "pedestrian", "unsure"]
        assert c.get(f"/api/runs/{rid}/tracks.csv").text == csv_before
        assert [t["label"] for t in c.get(f"/api/runs/{rid}/tracks").json()["tracks"]] == ["pedestrian", "unsure"]
        assert c.get(f"/api/sessions/{sid}/frames/19").content[:4] == b"\x89PNG"


def test_csv_export_matches_tracks(client: TestClient, session_zip: bytes, tmp_path: Path) -> None:
    sid = upload(client, session_zip)["session"]["id"]
    rid = run_and_wait(client, sid)["id"]
    tracks = client.get(f"/api/runs/{rid}/tracks").json()["tracks"]
    rows = list(csv.DictReader(io.StringIO(client.get(f"/api/runs/{rid}/tracks.csv").text)))
    assert list(rows[0]) == [
        "t", "frame", "id", "x", "y", "vx", "vy", "v", "status", "x_pred_1s", "y_pred_1s", "label", "label_source"
    ]
    assert {r["label"] for r in rows} == {""}
    points = {(t["id"], p["frame"]): p for t in tracks for p in t["points"]}
    assert len(rows) == len(points) > 0
    for r in rows:
        p = points[(int(r["id"]), int(r["frame"]))]
        assert float(r["x"]) == p["x"] and float(r["y"]) == p["y"] and float(r["t"]) == p["t"]
        assert r["status"] == p["status"]
        assert (r["x_pred_1s"] == "") == (p["x_pred_1s"] is None)

    # labelled dataset ?label=pedestrian: only pedestrian tracks; +1 s target = same track 4
    # frames later (tests/app/test_exports.py checks the full export)
    client.put(f"/api/runs/{rid}/labels", json={"labels": {"1": "pedestrian", "2": "noise"}})
    ds = list(csv.DictReader(io.StringIO(client.get(f"/api/runs/{rid}/export.csv?label=pedestrian").text)))
    assert list(ds[0])[:4] == ["t", "frame", "id", "x"] and list(ds[0])[-2:] == ["label", "label_source"]
    assert {r["id"] for r in ds} == {"1"} and {r["label"] for r in ds} == {"pedestrian"}
    conf = {p["frame"]: p for p in next(t for t in tracks if t["id"] == 1)["points"] if p["status"] == "confirmed"}
    by_t = {float(r["t"]): r for r in ds}
    first = min(conf)
    row = by_t[conf[first]["t"]]
    if all(first + k in conf for k in range(1, 5)):
        assert float(row["x_1s"]) == conf[first + 4]["x"]
        assert float(row["x_025s"]) == conf[first + 1]["x"]
    assert len([r for r in ds if r["status"] == "confirmed"]) == len(conf)
    assert len(ds) == len(next(t for t in tracks if t["id"] == 1)["points"])

    # both files load with the prediction package's reader (what `pipeline train` uses)
    from pipeline.predict.dataset import read_tracks_csv

    (tmp_path / "ds.csv").write_text(client.get(f"/api/runs/{rid}/export.csv?label=pedestrian").text)
    (tmp_path / "tr.csv").write_text(client.get(f"/api/runs/{rid}/tracks.csv").text)
    assert len(read_tracks_csv(tmp_path / "ds.csv")) == len(ds)
    assert len(read_tracks_csv(tmp_path / "tr.csv", confirmed_only=True)) == sum(
        r["status"] == "confirmed" for r in rows
    )

    m = client.get(f"/api/runs/{rid}/metrics").json()
    assert m["counts"]["pedestrian"] == 1 and m["counts"]["noise"] == 1
    assert m["counts"]["labelled_noise_share"] == 0.5
    assert m["tracking"] is None and "ground truth" in m["tracking_note"]
    assert set(m["prediction"]) >= {"online", "cv", "kalman"}
    assert m["prediction"]["cv"]["n"] > 0


def test_invalid_params_name_the_field(client: TestClient, session_zip: bytes) -> None:
    r = client.post("/api/params/validate", json={"detect": {"pats": {"red_min": 0}}})
    assert r.status_code == 422
    assert r.json()["detail"][0]["field"] == "detect.pats.red_min"
    r = client.post("/api/params/validate", json={"detect": {"pats": {"bogus": 1}}})
    assert r.status_code == 422 and r.json()["detail"][0]["field"] == "detect.pats.bogus"
    ok = client.post("/api/params/validate", json={"detect": {"pats": {"red_min": 6}}})
    assert ok.status_code == 200 and ok.json()["params"]["detect"]["pats"]["red_min"] == 6
    sid = upload(client, session_zip)["session"]["id"]
    r = client.post(f"/api/sessions/{sid}/runs", json={"params": {"detect": {"pats": {"red_min": 999}}}})
    assert r.status_code == 422 and r.json()["detail"][0]["field"] == "params.detect.pats.red_min"
    r = client.post(
        f"/api/sessions/{sid}/runs", json={"params": {"detect": {"exclusion": {"mask_path": "/etc/passwd"}}}}
    )
    assert r.status_code == 422 and r.json()["detail"][0]["field"] == "params.detect.exclusion.mask_path"
    assert client.get(f"/api/sessions/{sid}/runs").json() == []
    assert client.get("/api/params/defaults").json()["detect"]["pats"]["red_min"] == 5
    assert "properties" in client.get("/api/params/schema").json()


def test_unknown_ids_404(client: TestClient, session_zip: bytes) -> None:
    for path in ("/api/sessions/77", "/api/sessions/77/frames", "/api/sessions/77/runs", "/api/runs/88",
                 "/api/runs/88/results", "/api/runs/88/tracks", "/api/runs/88/tracks.csv",
                 "/api/runs/88/labels", "/api/runs/88/metrics", "/api/runs/88/export.csv",
                 "/api/presets/nope"):
        r = client.get(path)
        assert r.status_code == 404, path
        assert ("77" in r.json()["detail"]) or ("88" in r.json()["detail"]) or ("nope" in r.json()["detail"])
    assert client.delete("/api/sessions/77").status_code == 404
    assert client.post("/api/sessions/77/runs", json={}).status_code == 404
    sid = upload(client, session_zip)["session"]["id"]
    rid = run_and_wait(client, sid)["id"]
    r = client.put(f"/api/runs/{rid}/labels/999", json={"label": "noise"})
    assert r.status_code == 404 and "track 999" in r.json()["detail"]
    assert client.get(f"/api/sessions/{sid}/frames/{N_FRAMES}").status_code == 404
    r = client.put(f"/api/runs/{rid}/labels/1", json={"label": "cat"})
    assert r.status_code == 422


def test_presets_and_sessions_crud(client: TestClient, png_frames: list[bytes]) -> None:
    assert client.get("/api/presets").json() == []
    r = client.put("/api/presets/strict red", json={"params": {"detect": {"pats": {"red_min": 7}}}})
    assert r.status_code == 200 and r.json()["params"]["detect"]["pats"]["red_min"] == 7
    assert [p["name"] for p in client.get("/api/presets").json()] == ["strict red"]
    assert client.put("/api/presets/..%2Fx", json={"params": {}}).status_code in (404, 422)
    # several PNG files (not a zip) and a run from the preset
    files = [("files", (f"f{i}.png", d, "image/png")) for i, d in enumerate(png_frames[:8])]
    r = client.post("/api/sessions/upload", files=files, data={"name": "pngs"})
    assert r.status_code == 201 and r.json()["session"]["frame_count"] == 8
    sid = r.json()["session"]["id"]
    run = client.post(f"/api/sessions/{sid}/runs", json={"preset": "strict red"}).json()
    assert run["params"]["detect"]["pats"]["red_min"] == 7
    client.app.state.services.wait_run(run["id"])  # type: ignore[attr-defined]
    assert client.post("/api/sessions", json={"name": "pngs"}).status_code == 409
    assert client.delete("/api/presets/strict red").status_code == 204
    assert client.get("/api/presets/strict red").status_code == 404
    assert client.delete(f"/api/sessions/{sid}").status_code == 204
    assert client.get(f"/api/sessions/{sid}").status_code == 404
    assert client.get(f"/api/runs/{run['id']}").status_code == 404


def test_bad_uploads_store_nothing(client: TestClient, png_frames: list[bytes]) -> None:
    bad = make_zip(png_frames[:3], {"../evil.png": png_frames[0]}, folder="")
    r = client.post("/api/sessions/upload", files=[("files", ("a.zip", bad, "application/zip"))], data={"name": "x"})
    assert r.status_code == 422 and "../evil.png" in r.json()["detail"]
    trunc = make_zip([*png_frames[:3], png_frames[3][:200]])
    r = client.post("/api/sessions/upload", files=[("files", ("a.zip", trunc, "application/zip"))], data={"name": "x"})
    assert r.status_code == 422 and "frame3.png" in r.json()["detail"]
    r = client.post("/api/sessions/upload", files=[("files", ("a.txt", b"hello", "text/plain"))], data={"name": "x"})
    assert r.status_code == 422 and "not a PNG" in r.json()["detail"]
    assert client.get("/api/sessions").json() == []


def test_cancel_run(client: TestClient, session_zip: bytes) -> None:
    sid = upload(client, session_zip)["session"]["id"]
    svc = client.app.state.services  # type: ignore[attr-defined]
    # occupy the single worker so the next run is still queued when cancelled
    first = svc.create_run(sid)
    second = svc.create_run(sid)
    r = client.post(f"/api/runs/{second.id}/cancel")
    assert r.status_code == 200
    assert svc.wait_run(second.id).status == "cancelled"
    assert svc.wait_run(first.id).status == "done"


def _png(width: int, height: int) -> bytes:
    import numpy as np

    from pipeline.frames import encode_png

    return encode_png(np.zeros((height, width), np.uint8))


def test_error_details_keep_their_quotes(client: TestClient, png_frames: list[bytes]) -> None:
    """Messages that end in a quoted name keep the closing quote (it used to be stripped)."""
    r = client.post("/api/sessions/upload", files=[("files", ("f000.png", _png(300, 200), "image/png"))],
                    data={"name": "small"})
    assert r.status_code == 422
    assert r.json()["detail"] == (
        "f000.png: image is 300 x 200 px, expected 600 x 350 px for sensor config 'calyo-pulse-lab'"
    )
    r = client.post("/api/sessions/upload", files=[("other", ("x.png", png_frames[0], "image/png"))],
                    data={"name": "nofiles"})
    assert r.status_code == 422
    assert r.json()["detail"] == "files: no files uploaded; send one zip or PNG files in field 'files'"
    # the same message over the stream websocket
    sid = client.post("/api/sessions", json={"name": "ws-quotes"}).json()["id"]
    with client.websocket_connect(f"/api/sessions/{sid}/stream") as ws:
        ws.send_bytes(_png(300, 200))
        err = ws.receive_json()
    assert err["type"] == "error" and err["status"] == 422
    assert err["detail"] == "frame: image is 300 x 200 px, expected 600 x 350 px for sensor config 'calyo-pulse-lab'"
    # a message that is a KeyError's repr is still unwrapped, others are kept as written
    from app.api.deps import error_message

    assert error_message(KeyError("preset 'x' not found")) == "preset 'x' not found"
    assert error_message(ValueError("'quoted' start and 'end'")) == "'quoted' start and 'end'"


def test_upload_error_messages_name_the_right_file(client: TestClient, png_frames: list[bytes]) -> None:
    """A zip uploaded with other files is refused as such (not "not a PNG"); a corrupt zip
    member is named "<zip>:<member path>" like the CLI's ZipSource names it."""
    corr = make_zip(png_frames[:3])
    r = client.post(
        "/api/sessions/upload",
        files=[("files", ("corr.zip", corr, "application/zip")), ("files", ("f.png", png_frames[3], "image/png"))],
        data={"name": "mixed"},
    )
    assert r.status_code == 422
    assert r.json()["detail"] == (
        "files: corr.zip is a zip; a zip must be uploaded alone "
        "(send one zip, or PNG files, in field 'files'; this upload has 2 files)"
    )
    # PNG first, zip second: the same answer
    r = client.post(
        "/api/sessions/upload",
        files=[("files", ("f.png", png_frames[3], "image/png")), ("files", ("corr.zip", corr, "application/zip"))],
        data={"name": "mixed"},
    )
    assert r.status_code == 422 and r.json()["detail"].startswith("files: corr.zip is a zip; a zip must be uploaded alone")
    members = {f"corrupt2/c{i:02d}.png": png_frames[i] for i in range(5)}
    members["corrupt2/c05.png"] = png_frames[5][: len(png_frames[5]) // 2]
    bad = make_zip([], extra=members)
    r = client.post("/api/sessions/upload", files=[("files", ("corrupt.zip", bad, "application/zip"))],
                    data={"name": "corrupt"})
    assert r.status_code == 422
    assert r.json()["detail"].startswith("corrupt.zip:corrupt2/c05.png: "), r.json()["detail"]
    assert client.get("/api/sessions").json() == []


def test_path_params_errors_name_the_body_field(client: TestClient, session_zip: bytes) -> None:
    """Run, live and preset bodies hold the params under "params": the path-field errors say
    "params.predictor.model_path" like the body's other errors; /api/params/validate (whose body
    is the params) keeps "predictor.model_path"."""
    sid = upload(client, session_zip)["session"]["id"]
    body = {"params": {"predictor": {"model_path": "/etc/passwd"}}}
    for method, path in (("POST", f"/api/sessions/{sid}/runs"), ("PUT", f"/api/sessions/{sid}/live"),
                         ("PUT", "/api/presets/paths")):
        r = client.request(method, path, json=body)
        assert r.status_code == 422, (path, r.text)
        err = r.json()["detail"][0]
        assert (err["field"], err["loc"]) == ("params.predictor.model_path", ["params", "predictor", "model_path"]), path
        assert r.json()["message"].startswith("params.predictor.model_path: file paths are not accepted")
    r = client.post("/api/params/validate", json=body["params"])
    assert r.status_code == 422 and r.json()["detail"][0]["field"] == "predictor.model_path"
    assert client.get(f"/api/sessions/{sid}/runs").json() == [] and client.get("/api/presets").json() == []



def test_run_with_a_preset_and_partial_params_lays_the_params_over_the_preset(client: TestClient, session_zip: bytes) -> None:
    """Both given: the preset's params with the body's fields on top (deep merge), named after
    the preset; it used to take the defaults + the body and only borrow the preset's name."""
    preset = {"detect": {"preprocess": {"faint_ratio": 0.6, "faint_min_pixels": 300}, "pats": {"red_min": 5, "score_max": 12}}}
    assert client.put("/api/presets/tuned", json={"params": preset}).status_code == 200
    sid = upload(client, session_zip)["session"]["id"]
    r = client.post(f"/api/sessions/{sid}/runs", json={"preset": "tuned", "params": {"detect": {"pats": {"red_min": 6}}}})
    assert r.status_code == 202, r.text
    run = r.json()
    assert run["name"] == "tuned"
    pats, pre = run["params"]["detect"]["pats"], run["params"]["detect"]["preprocess"]
    assert (pats["red_min"], pats["score_max"]) == (6, 12)  # the body's field, the preset's other one
    assert (pre["faint_ratio"], pre["faint_min_pixels"]) == (0.6, 300)  # the preset's, not the defaults (0, 200)
    svc = client.app.state.services  # type: ignore[attr-defined]
    svc.wait_run(run["id"])
    # a name of its own; the merged values are validated like any params
    r = client.post(f"/api/sessions/{sid}/runs", json={"preset": "tuned", "params": {"tracker": {"kind": "nearest"}}, "name": "mine"})
    assert r.status_code == 202 and r.json()["name"] == "mine" and r.json()["params"]["detect"]["pats"]["score_max"] == 12
    assert r.json()["params"]["tracker"]["kind"] == "nearest"
    svc.wait_run(r.json()["id"])
    r = client.post(f"/api/sessions/{sid}/runs", json={"preset": "tuned", "params": {"detect": {"pats": {"red_min": -1}}}})
    assert r.status_code == 422 and r.json()["detail"][0]["field"] == "params.detect.pats.red_min"
    assert client.post(f"/api/sessions/{sid}/runs", json={"preset": "nope", "params": {}}).status_code == 404


def test_replay_checks_its_range_and_the_viewer_redirect_its_session(client: TestClient, session_zip: bytes) -> None:
    sid = upload(client, session_zip)["session"]["id"]
    r = client.get(f"/viser/s/{sid}/replay.html", params={"start": 30, "stop": 10})
    assert r.status_code == 422 and r.json()["detail"] == "start=30, stop=10: need 0 <= start <= stop"
    r = client.get(f"/viser/s/{sid}/replay.html", params={"start": -1})
    assert r.status_code == 422 and r.json()["detail"][0]["field"] == "start"
    r = client.get("/viser/s/9999/replay.html")
    assert r.status_code == 404 and r.json()["detail"] == "session 9999 not found"
    r = client.get("/viser/", params={"session": 9999}, follow_redirects=False)
    assert r.status_code == 404 and r.json()["detail"] == "session 9999 not found"
    r = client.get("/viser/", params={"session": sid}, follow_redirects=False)
    assert r.status_code == 307 and r.headers["location"] == f"/viser/s/{sid}/"


def test_a_max_gap_the_shipped_lstm_was_not_trained_with_is_refused_before_any_run(client: TestClient, session_zip: bytes) -> None:
    """predictor.max_gap_s other than the shipped LSTM's 0.375 s: 422 naming the field and the
    value it needs, for runs and live params alike; with kind cv the same value is fine."""
    sid = upload(client, session_zip)["session"]["id"]
    body = {"params": {"predictor": {"max_gap_s": 0.5}}}
    for method, path in (("POST", f"/api/sessions/{sid}/runs"), ("PUT", f"/api/sessions/{sid}/live")):
        r = client.request(method, path, json=body)
        assert r.status_code == 422, (path, r.text)
        err = r.json()["detail"][0]
        assert err["field"] == "params.predictor.max_gap_s" and "trained with max_gap_s = 0.375; got 0.5" in err["msg"]
    assert client.get(f"/api/sessions/{sid}/runs").json() == []
    ok = client.post(f"/api/sessions/{sid}/runs", json={"params": {"predictor": {"kind": "cv", "max_gap_s": 0.5}}})
    assert ok.status_code == 202, ok.text
