"""The default predictor on the simple cases of issue 22, with known answers.

For the rows with at least 1 s of history: a constant-velocity walker (exact positions, any
heading, 0.3-2.0 m/s, anywhere in the field of view) is forecast within 0.05 m of the truth,
and a standing person (0.05 m noise per axis) within 0.10 m of where they stand, each for at
least 95 % of the rows. Checked on the whole-table path and on the online per-frame path.
"""

from __future__ import annotations

import numpy as np

from pipeline.predict.api import make_predictor, predict_table
from pipeline.predict.dataset import TrackTable, table_from_arrays
from pipeline.predict.params import PredictorParams
from pipeline.predict.step import init_predict_state, predict_step
from pipeline.track.types import Track

RATE = 4.0


def walkers(rng: np.random.Generator, n: int = 60, seconds: float = 6.0) -> tuple[TrackTable, np.ndarray]:
    """n straight walkers; returns the table and the (N, 2) true positions 1 s later."""
    t = np.arange(0.0, seconds, 1.0 / RATE)
    ts, ids, xs, ys, fut = [], [], [], [], []
    for k in range(n):
        th = rng.uniform(0, 2 * np.pi)
        v = rng.uniform(0.3, 2.0)
        p0 = np.array([rng.uniform(-3, 3), rng.uniform(0.1, 3.6)])
        d = v * np.array([np.cos(th), np.sin(th)])
        t0 = rng.uniform(0, 100)  # any start time
        ts.append(t0 + t)
        ids += [k] * t.shape[0]
        xs.append(p0[0] + d[0] * t)
        ys.append(p0[1] + d[1] * t)
        fut.append(np.stack([p0[0] + d[0] * (t + 1), p0[1] + d[1] * (t + 1)], axis=1))
    tab = table_from_arrays(np.concatenate(ts), ids, np.concatenate(xs), np.concatenate(ys))
    return tab, np.concatenate(fut)


def standers(rng: np.random.Generator, n: int = 60, seconds: float = 8.0, noise: float = 0.05) -> tuple[TrackTable, np.ndarray]:
    t = np.arange(0.0, seconds, 1.0 / RATE)
    ts, ids, xs, ys, where = [], [], [], [], []
    for k in range(n):
        p0 = np.array([rng.uniform(-3, 3), rng.uniform(0.1, 3.6)])
        e = rng.normal(0, noise, (t.shape[0], 2))
        ts.append(t)
        ids += [k] * t.shape[0]
        xs.append(p0[0] + e[:, 0])
        ys.append(p0[1] + e[:, 1])
        where.append(np.tile(p0, (t.shape[0], 1)))
    return table_from_arrays(np.concatenate(ts), ids, np.concatenate(xs), np.concatenate(ys)), np.concatenate(where)


def history_ok(tab: TrackTable) -> np.ndarray:
    first = {}
    out = np.zeros(len(tab), dtype=bool)
    for i, (c, t) in enumerate(zip(tab.code.tolist(), tab.t.tolist(), strict=True)):
        first.setdefault(c, t)
        out[i] = t - first[c] >= 1.0 - 1e-9
    return out


def online(tab: TrackTable) -> np.ndarray:
    """Forecasts through predict_step, one frame per row index (all tracks together)."""
    pr = make_predictor(PredictorParams())
    st = init_predict_state()
    out = np.full((len(tab), 2), np.nan)
    codes = np.unique(tab.code)
    rows = {c: np.flatnonzero(tab.code == c) for c in codes.tolist()}
    for f in range(max(len(r) for r in rows.values())):
        trs, idx = [], []
        for c, r in rows.items():
            if f < len(r):
                i = int(r[f])
                trs.append(Track(id=int(c) + 1, t=float(tab.t[i]), x=float(tab.x[i]), y=float(tab.y[i]),
                                 vx=0.0, vy=0.0, status="confirmed", hits=f + 1, misses=0))
                idx.append(i)
        st, preds = predict_step(st, tuple(trs), pr)
        for tr, i in zip(trs, idx, strict=True):
            out[i] = (preds[tr.id].x, preds[tr.id].y)
            assert preds[tr.id].sigma_m is not None and preds[tr.id].sigma_m > 0
    return out


def test_constant_velocity_walkers_within_5_cm() -> None:
    tab, fut = walkers(np.random.default_rng(11))
    ok = history_ok(tab)
    err = np.hypot(*(predict_table(make_predictor(PredictorParams()), tab) - fut).T)  # type: ignore[arg-type]
    assert np.mean(err[ok] <= 0.05) >= 0.95, np.quantile(err[ok], [0.5, 0.95])


def test_standing_person_within_10_cm() -> None:
    tab, where = standers(np.random.default_rng(12))
    ok = history_ok(tab)
    err = np.hypot(*(predict_table(make_predictor(PredictorParams()), tab) - where).T)  # type: ignore[arg-type]
    assert np.mean(err[ok] <= 0.10) >= 0.95, np.quantile(err[ok], [0.5, 0.95])


def test_online_path_meets_the_same_tolerances() -> None:
    rng = np.random.default_rng(13)
    tab, fut = walkers(rng, n=15, seconds=4.0)
    err = np.hypot(*(online(tab) - fut).T)
    assert np.mean(err[history_ok(tab)] <= 0.05) >= 0.95
    st, where = standers(rng, n=15, seconds=4.0)
    err = np.hypot(*(online(st) - where).T)
    assert np.mean(err[history_ok(st)] <= 0.10) >= 0.95


def test_the_baselines_fail_a_tolerance_the_default_meets() -> None:
    """The tolerances discriminate: cv (two-point velocity) misses the standing case."""
    tab, where = standers(np.random.default_rng(12))
    ok = history_ok(tab)
    err = np.hypot(*(predict_table(make_predictor(PredictorParams(kind="cv")), tab) - where).T)  # type: ignore[arg-type]
    assert np.mean(err[ok] <= 0.10) < 0.5
