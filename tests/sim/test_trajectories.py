"""Trajectory simulator rules and dataset labels (known answers from the rules themselves)."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError

from pipeline.sim.trajectories import (
    DATASET_COLUMNS,
    TrajectoryParams,
    dataset_rows,
    simulate,
    summary,
    write_dataset,
)

PRM = TrajectoryParams()


@pytest.fixture(scope="module")
def trajs() -> list:
    return simulate(PRM, 20 * 60.0, np.random.default_rng(11))


def _inside(xy: np.ndarray, prm: TrajectoryParams) -> np.ndarray:
    return (
        (xy[:, 0] >= prm.x_range[0]) & (xy[:, 0] <= prm.x_range[1]) & (xy[:, 1] >= prm.y_range[0]) & (xy[:, 1] <= prm.y_range[1])
    )


def test_speeds_within_bounds_and_zero_when_paused(trajs: list) -> None:
    for tr in trajs:
        sp = np.hypot(tr.v[:, 0], tr.v[:, 1])
        moving = ~tr.paused
        assert np.all(sp[moving] >= 0.5 - 1e-9) and np.all(sp[moving] <= 2.0 + 1e-9)
        assert np.all(sp[tr.paused] == 0.0)


def test_positions_follow_velocities_and_stay_inside(trajs: list) -> None:
    for tr in trajs:
        assert np.all(_inside(tr.xy, PRM))
        step = tr.xy[1:] - tr.xy[:-1]
        np.testing.assert_allclose(step, tr.v[:-1] * PRM.dt, atol=1e-12)


def test_leaving_the_area_ends_the_pedestrian(trajs: list) -> None:
    end_step = int(20 * 60 * PRM.rate_hz)
    for tr in trajs:
        last_step = tr.step0 + len(tr.xy) - 1
        nxt = tr.xy[-1] + tr.v[-1] * PRM.dt
        if last_step < end_step - 1:  # not cut by the end of the simulation
            assert not _inside(nxt[None, :], PRM)[0]


def test_spawn_interval_and_entry_on_boundary_heading_inwards(trajs: list) -> None:
    starts = np.array([tr.step0 for tr in trajs])
    gaps = np.diff(starts)
    assert gaps.min() >= 2 * PRM.rate_hz and gaps.max() <= 8 * PRM.rate_hz
    assert [tr.id for tr in trajs] == list(range(1, len(trajs) + 1))
    for tr in trajs:
        x, y = tr.xy[0]
        on_edge = min(abs(x - PRM.x_range[0]), abs(x - PRM.x_range[1]), abs(y - PRM.y_range[0]), abs(y - PRM.y_range[1]))
        assert on_edge < 1e-9
        assert len(tr.xy) >= 1


def test_pauses_last_2_to_20_s_and_then_resume() -> None:
    prm = TrajectoryParams(pause_prob=0.05, x_range=(-30.0, 30.0), y_range=(-30.0, 30.0), speed_range=(0.5, 0.6))
    trajs = simulate(prm, 6 * 60.0, np.random.default_rng(5))
    runs = 0
    for tr in trajs:
        p = tr.paused.astype(int)
        d = np.diff(np.concatenate([[0], p, [0]]))
        starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
        for s, e in zip(starts, ends, strict=True):
            if e >= len(p):  # cut by the end of the trajectory
                continue
            runs += 1
            assert 2 * prm.rate_hz <= e - s <= 20 * prm.rate_hz
            assert not tr.paused[e]  # walks on afterwards
            assert np.hypot(*tr.v[e]) >= 0.5 - 1e-9
    assert runs > 10


def test_sharp_turns_happen_about_once_per_100_steps() -> None:
    prm = TrajectoryParams(heading_noise_std_deg=0.0, pause_prob=0.0, x_range=(-300.0, 300.0), y_range=(-300.0, 300.0), spawn_interval_s=(100.0, 100.0))
    trajs = simulate(prm, 400.0, np.random.default_rng(2))
    ang = []
    for tr in trajs:
        h = np.arctan2(tr.v[:, 1], tr.v[:, 0])
        dh = np.angle(np.exp(1j * np.diff(h)))
        ang.extend(dh.tolist())
    a = np.abs(np.asarray(ang))
    turns = a > 1e-9
    assert a.max() <= math.radians(45.0) + 1e-9
    assert 0.003 < turns.mean() < 0.02


def test_dataset_labels_are_exactly_the_rows_with_a_future(trajs: list, tmp_path: Path) -> None:
    rows = dataset_rows(trajs, PRM)
    by_id: dict[int, list[dict]] = {}
    for r in rows:
        by_id.setdefault(int(r["id"]), []).append(r)
    ids_in_order = [int(r["id"]) for r in rows]
    assert ids_in_order == sorted(ids_in_order)  # grouped per pedestrian
    for rs in by_id.values():
        ts = [r["t"] for r in rs]
        assert ts == sorted(ts)
        for i, r in enumerate(rs):
            if i + 4 < len(rs):
                assert r["x_1s"] == rs[i + 4]["x"] and r["y_1s"] == rs[i + 4]["y"]
                assert abs(rs[i + 4]["t"] - r["t"] - 1.0) < 1e-9
            else:
                assert r["x_1s"] is None and r["y_1s"] is None
            if i + 1 < len(rs):
                assert r["x_025s"] == rs[i + 1]["x"]
            else:
                assert r["x_025s"] is None
    s = summary(trajs, PRM)
    assert s["labelled_rows_1s"] == sum(1 for r in rows if r["x_1s"] is not None)
    out = tmp_path / "d.csv"
    write_dataset(rows, out)
    with out.open() as fh:
        rd = list(csv.reader(fh))
    assert tuple(rd[0]) == DATASET_COLUMNS
    assert len(rd) == len(rows) + 1
    last = rd[-1]
    assert last[8] == "" and last[9] == ""  # the last row of a pedestrian has no +1 s label


def test_same_seed_same_csv_and_params_reject_unknown(tmp_path: Path) -> None:
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    write_dataset(dataset_rows(simulate(PRM, 120.0, np.random.default_rng(3)), PRM), a)
    write_dataset(dataset_rows(simulate(PRM, 120.0, np.random.default_rng(3)), PRM), b)
    assert a.read_bytes() == b.read_bytes()
    with pytest.raises(ValidationError, match="spawn_every"):
        TrajectoryParams.model_validate({"spawn_every": 3})
    with pytest.raises(ValidationError, match="speed_range"):
        TrajectoryParams.model_validate({"speed_range": (2.0, 1.0)})


def test_ninety_minutes_gives_about_1080_sequences() -> None:
    """Known answer from the rules: 5400 s / mean spawn gap 5 s = 1080 pedestrians (+- 5 %)."""
    trajs = simulate(PRM, 90 * 60.0, np.random.default_rng(1))
    assert 1026 <= len(trajs) <= 1134
