"""Tracks that walk out of the field of view, and the real-motion windows of the UCY data."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pipeline.track.params import TrackerParams
from pipeline.track.realmotion import FOV, Window, cut, draw_windows, load_ucy, occupancy
from pipeline.track.step import init_track_state, track_step
from tests.track.helpers import det


def _ids(frames: list[list[tuple[float, float]]], fov: tuple[float, float, float, float] | None) -> list[set[int]]:
    params = TrackerParams()
    state = init_track_state(params, fov)
    out = []
    for k, xy in enumerate(frames):
        state, o = track_step(state, [det(x, y) for x, y in xy], 0.25 * k, params)
        out.append({tr.id for tr in o.tracks})
    return out


def test_a_track_that_walks_out_of_the_view_is_retired_and_not_handed_on() -> None:
    """A walks right at 1 m/s and leaves the view at x = 3 m after frame 19; B enters at the same
    spot 1 s later walking left. With the field of view A's track ends on its first miss outside
    the view and B gets a new ID; without it A coasts (reported outside the view) and its
    hidden track takes B's first detections, so B gets A's ID."""
    a = [(-1.75 + 0.25 * k, 2.0) for k in range(20)]  # last seen at x = 2.99
    frames: list[list[tuple[float, float]]] = [[p] for p in a] + [[] for _ in range(4)]
    frames += [[(2.9 - 0.25 * k, 2.1)] for k in range(12)]
    with_fov = _ids(frames, FOV)
    blind = _ids(frames, None)
    assert with_fov[19] == {1} and with_fov[20] == set()
    assert blind[20] == {1}  # coasting at x ~ 3.2 m, outside the image
    assert {i for s in with_fov[24:] for i in s} == {2}
    assert {i for s in blind[24:] for i in s} == {1}


def test_load_ucy_reads_frames_as_seconds_and_names_bad_lines(tmp_path: Path) -> None:
    f = tmp_path / "r.txt"
    f.write_text("0\t1\t1.0\t2.0\n10\t1\t1.4\t2.0\n")
    df = load_ucy(f)
    assert df["t"].tolist() == [0.0, 0.4] and df["id"].tolist() == [1, 1]
    f.write_text("0\t1\t1.0\t2.0\n10\t1\tx\t2.0\n")
    with pytest.raises(ValueError, match=r"r\.txt: line 2"):
        load_ucy(f)


def test_cut_rotates_about_the_centre_into_the_view_and_interpolates() -> None:
    """One person walking +x at 1 m/s through (10, 5) at t = 2 s; the window is centred on
    (10, 5), rotated +90 deg: they walk +y through the middle of the view (0, 1.85)."""
    rec = pd.DataFrame({"t": np.arange(0.0, 4.01, 0.4), "id": 7, "x": 8.0 + np.arange(0.0, 4.01, 0.4), "y": 5.0})
    gt = cut(rec, Window(t0=0.0, seconds=4.0, centre=(10.0, 5.0), angle_rad=np.pi / 2))
    assert gt["id"].unique().tolist() == [1]
    row = gt[gt["t"] == 2.0].iloc[0]
    assert (row["x"], row["y"]) == pytest.approx((0.0, 1.85))
    assert np.allclose(np.diff(gt["y"]), 0.25) and np.allclose(gt["x"], 0.0)
    assert gt["y"].between(FOV[2], FOV[3]).all()  # rows outside the view are dropped
    assert len(gt) == 15  # y = 0.1, 0.35, .. 3.6


def test_drawn_windows_hold_the_asked_number_of_people() -> None:
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 120.0, 0.4)
    rows = [pd.DataFrame({"t": t, "id": i, "x": -6.0 + 0.1 * t + i, "y": 0.7 * i}) for i in range(5)]
    rec = pd.concat(rows, ignore_index=True)
    wins = draw_windows(rec, 3, 20.0, rng, min_people=2.0, max_people=4)
    for _w, gt in wins:
        mean, peak = occupancy(gt, 80)
        assert mean >= 2.0 and peak <= 4
