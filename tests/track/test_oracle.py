"""The oracle replay (tracker on ground-truth detections): known answers on scripted walkers."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pipeline.track.oracle import main, oracle_detections, oracle_scores, replay
from pipeline.track.params import TrackerParams


def _gt(tmp_path: Path, frames: int = 40, invisible: tuple[int, ...] = ()) -> Path:
    """Two walkers on parallel lines 2 m apart at 0.4 m/s, 4 Hz, inside the default field of
    view, as a rendered session's CSV."""
    rows = []
    for k in range(frames):
        for wid, y in ((1, 1.5), (2, 3.5)):
            x = -2.0 + 0.1 * k if wid == 1 else 2.0 - 0.1 * k
            vis = 0 if (wid == 2 and k in invisible) else 1
            rows.append({"frame": k, "t": 0.25 * k, "id": wid, "x": x, "y": y, "vx": 0.0, "vy": 0.0, "visible": vis})
    d = tmp_path / "sess"
    d.mkdir()
    pd.DataFrame(rows).to_csv(d / "ground_truth.csv", index=False)
    return d


def test_oracle_detections_add_seeded_noise_and_merge_close_walkers() -> None:
    xy = np.array([[0.0, 1.0], [0.3, 1.0], [2.0, 2.0]])
    exact = oracle_detections(xy, 0.0, 0.0, np.random.default_rng(0))
    assert [(d.x, d.y) for d in exact] == [(0.0, 1.0), (0.3, 1.0), (2.0, 2.0)]
    merged = oracle_detections(xy, 0.0, 0.5, np.random.default_rng(0))
    assert [(round(d.x, 9), d.y) for d in merged] == [(0.15, 1.0), (2.0, 2.0)]
    a = oracle_detections(xy, 0.1, 0.0, np.random.default_rng(7))
    b = oracle_detections(xy, 0.1, 0.0, np.random.default_rng(7))
    assert [(d.x, d.y) for d in a] == [(d.x, d.y) for d in b]
    noise = np.array([[d.x, d.y] for d in a]) - xy
    assert np.allclose(noise, np.random.default_rng(7).normal(0.0, 0.1, size=(3, 2)))


def test_replay_on_exact_detections_keeps_two_ids_and_scores_them(tmp_path: Path) -> None:
    d = _gt(tmp_path)
    trk = replay(pd.read_csv(d / "ground_truth.csv"), TrackerParams(), 0.0, 0.0, 0)
    assert sorted(trk["id"].unique().tolist()) == [1, 2]
    # each walker keeps its ID: ID of the track nearest walker 1's line stays one value
    low = trk[trk["y"] < 2.5]
    assert low["id"].nunique() == 1 and np.allclose(low["y"], 1.5, atol=1e-6)
    (sc,) = oracle_scores([d], TrackerParams(), 0.0, 0.0)
    first = int(trk["frame"].min())  # frames before the first confirmation are misses
    assert sc["id_switches"] == 0 and sc["n_track_ids"] == 2
    assert sc["mota"] == pytest.approx(1.0 - 2 * first / 80)
    assert sc["idf1"] == pytest.approx(2 * (80 - 2 * first) / (80 + len(trk)))


def test_invisible_walkers_give_no_detection_and_are_dont_care(tmp_path: Path) -> None:
    d = _gt(tmp_path, invisible=tuple(range(20, 23)))
    gt = pd.read_csv(d / "ground_truth.csv")
    trk = replay(gt, TrackerParams(), 0.0, 0.0, 0)
    full = replay(gt.assign(visible=1), TrackerParams(), 0.0, 0.0, 0)
    assert len(full) - len(trk) == 2  # misses 2 and 3 are hidden (report_max_misses 1)
    (sc,) = oracle_scores([d], TrackerParams(), 0.0, 0.0)
    assert sc["id_switches"] == 0 and sc["n_track_ids"] == 2  # walker 2 coasts through the gap
    # the 3 invisible walker-frames are don't-care, not misses: 77 objects scored, and the
    # reported coasting row over them is removed, not a false positive
    assert sc["num_objects"] == 77 and sc["removed_dont_care"] == 1
    assert sc["num_false_positives"] == 0 and sc["false_tracks"] == 0


def test_detections_root_keeps_only_the_walkers_a_real_run_found(tmp_path: Path) -> None:
    d = _gt(tmp_path)
    gt = pd.read_csv(d / "ground_truth.csv")
    # a "real run" that found walker 1 in every frame and walker 2 only in frames >= 20
    w = gt[(gt["id"] == 1) | (gt["frame"] >= 20)]
    run_dir = tmp_path / "runs" / d.name
    run_dir.mkdir(parents=True)
    w.assign(x=w["x"] + 0.2)[["frame", "x", "y"]].to_csv(run_dir / "detections.csv", index=False)
    (sc,) = oracle_scores([d], TrackerParams(), 0.0, 0.0, detections_root=tmp_path / "runs")
    (full,) = oracle_scores([d], TrackerParams(), 0.0, 0.0)
    assert full["num_misses"] + 20 == sc["num_misses"]  # walker 2's first 20 frames are lost
    trk = replay(gt, TrackerParams(), 0.0, 0.0, 0, found={0: np.array([[9.0, 9.0]])})
    assert trk.empty  # nothing found within 0.3 m, in frame 0 or (absent) any other
    with pytest.raises(FileNotFoundError, match="no detections.csv"):
        oracle_scores([d], TrackerParams(), 0.0, 0.0, detections_root=tmp_path / "nowhere")


def test_cli_json_and_clear_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    d = _gt(tmp_path)
    assert main([str(d), "--sigma", "0", "0.05", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["sigma_m"] for r in rows] == [0.0, 0.05]
    assert main([str(tmp_path / "missing")]) == 2
    assert "missing: no ground_truth.csv" in capsys.readouterr().err
    assert main([str(d), "--sigma", "-0.1"]) == 2
    assert "must be >= 0" in capsys.readouterr().err
    bad = tmp_path / "bad"
    bad.mkdir()
    pd.read_csv(d / "ground_truth.csv").drop(columns="y").to_csv(bad / "ground_truth.csv", index=False)
    assert main([str(bad)]) == 2
    err = capsys.readouterr().err
    assert "bad/ground_truth.csv" in err and "missing column(s) y" in err
    gt = pd.read_csv(d / "ground_truth.csv")
    gt.loc[3, "visible"] = np.nan
    gt.to_csv(bad / "ground_truth.csv", index=False)
    assert main([str(bad)]) == 2
    assert "line 5: column 'visible': '' is not an integer" in capsys.readouterr().err
