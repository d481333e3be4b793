"""End to end: render a short session, run `track` on it, score it with `evaluate-tracking`."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import pytest

from pipeline.cli import main
from pipeline.sim.scenes import load_scene
from pipeline.sim.session import simulate_session


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("corridor")
    simulate_session(load_scene("corridor"), 4.0, 11, out)  # 16 frames
    return out


@pytest.mark.parametrize("kind", ["kalman", "nearest"])
def test_track_cli_writes_csvs_and_summary(
    session: Path, tmp_path: Path, kind: str, capsys: pytest.CaptureFixture[str]
) -> None:
    params = tmp_path / "p.json"
    params.write_text(json.dumps({"tracker": {"kind": kind}, "predictor": {"kind": "cv"}}))
    out = tmp_path / "out"
    assert main(["track", str(session), "--out", str(out), "--params", str(params), "--no-progress"]) == 0

    with (out / "detections.csv").open() as fh:
        det = list(csv.DictReader(fh))
    assert list(det[0]) == [
        "frame", "t", "band", "x", "y", "n_points", "extent_m", "x0", "y0", "x1", "y1", "liveness",
    ]
    assert "" not in {r["liveness"] for r in det}  # detect.liveness is on by default
    with (out / "tracks.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert rows, "no confirmed tracks on the corridor scene"
    assert list(rows[0]) == [
        "t", "frame", "id", "x", "y", "vx", "vy", "v", "status", "x_pred_1s", "y_pred_1s",
    ]
    assert {r["status"] for r in rows} <= {"confirmed", "coasting"}
    ids = sorted({int(r["id"]) for r in rows})
    assert ids == list(range(1, len(ids) + 1))
    hit = [r for r in rows if r["status"] == "confirmed"]
    assert hit and all(r["x_pred_1s"] != "" for r in hit)  # the cv predictor ran

    summary = json.loads((out / "summary.json").read_text())
    assert summary["params"]["tracker"]["kind"] == kind
    assert summary["counts"]["frames"] == 16
    assert summary["counts"]["detections"] == len(det)
    assert summary["counts"]["track_rows"] == len(rows)
    # timings are printed figures, not asserted (speed is `python -m pipeline bench`'s); the
    # summary has one per stage that ran, each a finite number of milliseconds
    stages = summary["timings"]["mean_ms_per_frame"]
    assert {"detect", "track", "predict", "total"} <= set(stages), sorted(stages)
    assert all(isinstance(v, float | int) and math.isfinite(v) for v in stages.values()), stages

    capsys.readouterr()
    gt = session / "ground_truth.csv"
    assert main(["evaluate-tracking", "--tracks", str(out / "tracks.csv"), "--gt", str(gt), "--json"]) == 0
    scores = json.loads(capsys.readouterr().out)
    assert scores["num_frames"] == 16
    from pipeline.metrics.tracking import evaluate_files

    want = evaluate_files(out / "tracks.csv", gt).as_dict()  # the CLI prints the library's scores
    for key in ("mota", "idf1", "hota", "recall", "precision"):
        assert scores[key] == pytest.approx(want[key], abs=1e-4), key
    assert scores["id_switches"] == want["id_switches"] and scores["n_track_ids"] == want["n_track_ids"]
    assert scores["n_track_ids"] == len(ids)


def test_bench_tracking_table_on_given_sessions_and_params(session: Path, tmp_path: Path) -> None:
    """`bench --only tracking --params P --sessions S...` scores exactly the given sessions with
    the given settings (the README's per-session table); a session without ground truth is
    refused by name."""
    import argparse

    from pipeline.metrics.tracking import evaluate_files
    from pipeline.track.bench import bench

    params = tmp_path / "p.json"
    params.write_text(json.dumps({"tracker": {"kalman": {"min_displacement_m": 0.3}}}))
    args = argparse.Namespace(only=["tracking"], params=str(params), sessions=[str(session)],
                              seed=7, frames=8)
    res = bench(args)
    assert list(res["tracking_scenes"]) == [session.name]
    assert res["tracking_params"] == str(params)
    assert res["track_ms_per_frame_10_tracks_params"]["cpu_ms"] > 0
    # the kalman column is what `track --params P` + `evaluate-tracking` give
    out = tmp_path / "out"
    assert main(["track", str(session), "--out", str(out), "--params", str(params),
                 "--predictor", "none", "--no-progress"]) == 0
    want = evaluate_files(out / "tracks.csv", session / "ground_truth.csv").as_dict()
    got = res["tracking_scenes"][session.name]["kalman"]
    assert got["mota"] == pytest.approx(round(want["mota"], 4)) and got["id_switches"] == want["id_switches"]
    bare = tmp_path / "bare"
    bare.mkdir()
    args.sessions = [str(bare)]
    with pytest.raises(SystemExit, match="bare has no ground_truth.csv"):
        bench(args)
