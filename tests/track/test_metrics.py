"""The tracking-metric wrapper on tiny hand-computed cases."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pandas as pd
import pytest

from pipeline.metrics.tracking import evaluate, register

T = [0.0, 0.25, 0.5, 0.75]


def gt_two(visible: list[int] | None = None) -> pd.DataFrame:
    """Two pedestrians standing at (0, 1) and (2, 1) for 4 frames."""
    return pd.DataFrame(
        dict(
            frame=[f for f in range(4) for _ in (0, 1)],
            t=[T[f] for f in range(4) for _ in (0, 1)],
            id=[1, 2] * 4,
            x=[0.0, 2.0] * 4,
            y=[1.0] * 8,
            vx=[0.0] * 8,
            vy=[0.0] * 8,
            visible=visible if visible is not None else [1] * 8,
        )
    )


def hyp(rows: list[tuple[int, int, float, float]]) -> pd.DataFrame:
    return pd.DataFrame(
        [dict(t=T[f], frame=f, id=i, x=x, y=y) for f, i, x, y in rows]
    )


def test_mota_idf1_by_hand() -> None:
    # Pedestrian 1 is followed by ID 7 (frames 0-1) then ID 8 (frames 2-3): one switch.
    # Pedestrian 2 is followed by ID 9 in frames 0-2 and missed in frame 3.
    # ID 5 is clutter at (-2, 3) in frames 1-3: three false positives.
    rows = [(0, 7, 0.1, 1.0), (1, 7, 0.1, 1.0), (2, 8, 0.0, 1.2), (3, 8, 0.0, 1.2)]
    rows += [(f, 9, 2.0, 1.0) for f in range(3)]
    rows += [(f, 5, -2.0, 3.0) for f in (1, 2, 3)]
    s = evaluate(hyp(rows), gt_two(), radius=0.5)
    # MOTA = 1 - (FN 1 + FP 3 + IDSW 1) / 8 GT = 3/8
    assert (s.num_misses, s.num_false_positives, s.id_switches) == (1, 3, 1)
    assert s.mota == pytest.approx(3 / 8)
    # IDF1: best one-to-one ID mapping 1<->7 (or 8: 2 frames), 2<->9 (3 frames): IDTP = 5;
    # 2 IDTP / (8 GT rows + 10 hypothesis rows) = 10 / 18
    assert s.idf1 == pytest.approx(10 / 18)
    # MOTP: matched distances 0.1, 0.1, 0.2, 0.2, 0, 0, 0 over 7 matches
    assert s.motp_m == pytest.approx(0.6 / 7)
    assert s.n_track_ids == 4
    assert s.false_tracks == 1 and s.noise_ids == 1 and s.noise_id_share == pytest.approx(0.25)
    # pedestrian 1 covered 4/4 frames (mostly tracked), pedestrian 2 3/4 < 80 % (partially)
    assert (s.mostly_tracked, s.partially_tracked, s.mostly_lost) == (1, 1, 0)


def test_radius_decides_a_match() -> None:
    rows = [(f, 1, 0.0, 1.45) for f in range(4)] + [(f, 2, 2.0, 1.55) for f in range(4)]
    s = evaluate(hyp(rows), gt_two(), radius=0.5)
    assert (s.num_matches, s.num_false_positives, s.num_misses) == (4, 4, 4)
    assert s.mota == pytest.approx(1 - 8 / 8)


def test_invisible_ground_truth_is_dont_care() -> None:
    # Pedestrian 2 is invisible in frames 2-3. ID 9 follows it anyway: those rows are neither
    # false positives nor matches, and the invisible frames are not misses.
    vis = [1, 1, 1, 1, 1, 0, 1, 0]
    rows = [(f, 7, 0.0, 1.0) for f in range(4)] + [(f, 9, 2.0, 1.0) for f in range(4)]
    s = evaluate(hyp(rows), gt_two(vis), radius=0.5)
    assert (s.num_objects, s.num_matches, s.num_false_positives, s.num_misses) == (6, 6, 0, 0)
    assert s.mota == pytest.approx(1.0) and s.idf1 == pytest.approx(1.0)
    assert s.removed_dont_care == 2
    # Not following it is not a miss either.
    rows = [(f, 7, 0.0, 1.0) for f in range(4)] + [(f, 9, 2.0, 1.0) for f in range(2)]
    s = evaluate(hyp(rows), gt_two(vis), radius=0.5)
    assert (s.num_misses, s.mota) == (0, pytest.approx(1.0))


def test_hota_by_hand() -> None:
    # One pedestrian, one ID always 0.25 m off: similarity 1 - 0.25/0.5 = 0.5. HOTA is 1 for
    # the alphas 0.05..0.50 (10 of the 19 thresholds) and 0 above: mean 10/19.
    gt = gt_two()
    gt = gt[gt["id"] == 1]
    s = evaluate(hyp([(f, 3, 0.25, 1.0) for f in range(4)]), gt, radius=0.5)
    assert s.hota == pytest.approx(10 / 19)
    perfect = evaluate(hyp([(f, 3, 0.0, 1.0) for f in range(4)]), gt, radius=0.5)
    assert perfect.hota == pytest.approx(1.0) and perfect.mota == pytest.approx(1.0)
    # Two IDs each covering half the frames: DetA 1, AssA = 1/2, HOTA = sqrt(1/2).
    half = evaluate(hyp([(0, 3, 0, 1), (1, 3, 0, 1), (2, 4, 0, 1), (3, 4, 0, 1)]), gt, 0.5)
    assert half.hota == pytest.approx(0.5**0.5)


def test_frames_matched_by_nearest_time_without_a_frame_column() -> None:
    rows = hyp([(f, 7, 0.0, 1.0) for f in range(4)] + [(f, 9, 2.0, 1.0) for f in range(4)])
    rows = rows.drop(columns=["frame"])
    rows["t"] = rows["t"] + 0.04  # timestamps a little off
    s = evaluate(rows, gt_two(), radius=0.5)
    assert s.num_matches == 8 and s.mota == pytest.approx(1.0)


def test_cli_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    gt_two().to_csv(tmp_path / "gt.csv", index=False)
    hyp([(f, 7, 0.0, 1.0) for f in range(4)]).to_csv(tmp_path / "tracks.csv", index=False)
    parser = argparse.ArgumentParser()
    register(parser.add_subparsers())
    args = parser.parse_args(
        ["evaluate-tracking", "--tracks", str(tmp_path / "tracks.csv"), "--gt",
         str(tmp_path / "gt.csv"), "--json"]
    )
    assert args.func(args) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["num_misses"] == 4 and s["mota"] == pytest.approx(0.5)


def test_ground_truth_outside_the_image_is_dont_care() -> None:
    gt = gt_two()
    gt.loc[gt["id"] == 2, "x"] = 3.4  # pedestrian 2 walks outside x <= 3.0
    rows = hyp([(f, 7, 0.0, 1.0) for f in range(4)])
    assert evaluate(rows, gt, 0.5).num_misses == 4
    s = evaluate(rows, gt, 0.5, fov=(-3.0, 3.0, 0.1, 3.6))
    assert (s.num_objects, s.num_misses, s.mota) == (4, 0, pytest.approx(1.0))
