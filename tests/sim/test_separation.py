"""Walkers keep their distance (scene ``min_separation_m``): known answers on scripted paths."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.sim.scenes import Scene, Walker, WalkerPath, build_paths, separate_paths


def _scene(walkers: list[Walker], sep: float) -> Scene:
    return Scene(name="t", walkers=walkers, min_separation_m=sep, motion="schedule")


def _positions(paths: list[WalkerPath], ts: np.ndarray) -> np.ndarray:
    """(len(ts), n, 2) positions; NaN where a walker is not active."""
    out = np.full((ts.size, len(paths), 2), np.nan)
    for k, t in enumerate(ts):
        for i, p in enumerate(paths):
            if p.active(float(t)):
                out[k, i] = p.state(float(t))[0]
    return out


# two walkers meeting head-on at t = 2 s, then standing 2 s at the end of their leg
HEAD_ON = [
    Walker(waypoints=[(-2.0, 2.0), (2.0, 2.0)], speed=1.0, speed_jitter=0.0,
           pauses=[{"at": 1, "seconds": 2.0}]),  # type: ignore[list-item]
    Walker(waypoints=[(2.0, 2.0), (-2.0, 2.0)], speed=1.0, speed_jitter=0.0,
           pauses=[{"at": 1, "seconds": 2.0}]),  # type: ignore[list-item]
]


def test_head_on_walkers_pass_each_other_at_a_distance() -> None:
    rng = np.random.default_rng(0)
    plain = build_paths(_scene(HEAD_ON, 0.0), 10.0, rng)
    kept = build_paths(_scene(HEAD_ON, 0.5), 10.0, np.random.default_rng(0))
    ts = np.arange(0.0, 4.0, 0.05)
    a, b = _positions(plain, ts), _positions(kept, ts)
    gap_plain = np.hypot(*(a[:, 0] - a[:, 1]).T)
    gap_kept = np.hypot(*(b[:, 0] - b[:, 1]).T)
    assert gap_plain.min() < 0.05  # without it they walk through each other at t = 2 s
    assert gap_kept.min() >= 0.5 - 1e-6
    # they pass side by side: where their x are equal, y differs by ~min_separation_m; the one
    # that gives way steps to its own right (walker 2 heads -x, its right is +y)
    k = int(np.argmin(np.abs(b[:, 0, 0] - b[:, 1, 0])))
    assert abs(b[k, 0, 1] - b[k, 1, 1]) >= 0.45
    assert b[k, 1, 1] > b[k, 0, 1]
    # ... and are back on schedule (at the end of their legs) once the detour is made up
    assert kept[0].state(5.5)[0] == pytest.approx([2.0, 2.0], abs=0.02)
    assert kept[1].state(5.5)[0] == pytest.approx([-2.0, 2.0], abs=0.02)
    speeds = [np.hypot(*p.state(float(t))[1]) for p in kept for t in ts]
    assert max(speeds) <= 1.3  # catch_up x speed (1.2), plus the odd overlap push


def test_zero_separation_keeps_the_independent_paths() -> None:
    plain = build_paths(_scene(HEAD_ON, 0.0), 10.0, np.random.default_rng(1))
    for p, w in zip(plain, HEAD_ON, strict=True):
        assert p.xy[0].tolist() == list(w.waypoints[0]) and p.xy[-1].tolist() == list(w.waypoints[-1])
        assert p.t.size == 3  # one straight leg and the pause: no re-simulated keyframes


def test_a_standing_walker_is_walked_around_not_run_over() -> None:
    walkers = [
        Walker(waypoints=[(0.0, 2.0)], pauses=[{"at": 0, "seconds": 8.0}]),  # type: ignore[list-item]
        Walker(waypoints=[(-2.0, 2.0), (2.0, 2.0)], speed=1.0, speed_jitter=0.0),
    ]
    paths = build_paths(_scene(walkers, 0.5), 8.0, np.random.default_rng(2))
    ts = np.arange(0.0, 4.0, 0.05)
    pos = _positions(paths, ts)
    assert np.hypot(*(pos[:, 0] - pos[:, 1]).T).min() >= 0.5 - 1e-6
    moved = np.hypot(*(pos[:, 0] - np.array([0.0, 2.0])).T).max()
    assert moved < 0.05  # the walker turns early enough: the standing one is not pushed


def test_separation_is_deterministic_and_keeps_the_active_interval() -> None:
    area = (-2.3, 2.1, 1.2, 3.3)
    crowd = [Walker(waypoints=[(-1.5 + 0.6 * i, 1.5 + 0.3 * i)], random_duration_s=18.0, area=area) for i in range(6)]
    sc = Scene(name="crowd", walkers=crowd, min_separation_m=0.5, motion="schedule")
    a = build_paths(sc, 20.0, np.random.default_rng(5))
    b = build_paths(sc, 20.0, np.random.default_rng(5))
    for p, q in zip(a, b, strict=True):
        assert np.array_equal(p.t, q.t) and np.array_equal(p.xy, q.xy)
    raw = build_paths(sc.model_copy(update={"min_separation_m": 0.0}), 20.0, np.random.default_rng(5))
    again = separate_paths(raw, 0.5, 20.0)
    for p, q, r in zip(a, again, raw, strict=True):
        assert np.array_equal(p.xy, q.xy)
        assert p.t[0] == r.t[0] and p.t[-1] == r.t[-1]
