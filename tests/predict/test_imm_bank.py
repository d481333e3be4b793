"""The default ``imm`` predictor: online == table, spread sane and growing with noise."""

from __future__ import annotations

import numpy as np

from pipeline.metrics.prediction import euclidean_errors
from pipeline.predict.api import make_predictor, spread_table
from pipeline.predict.bank import BankPredictor
from pipeline.predict.dataset import table_from_arrays, targets_of
from pipeline.predict.imm import SIGMA_95
from pipeline.predict.params import PredictorParams
from pipeline.predict.realdata import validation_tables
from pipeline.predict.types import History


def curvy(rng: np.random.Generator, n: int, rows: int, noise: float):  # type: ignore[no-untyped-def]
    t = np.arange(rows) * 0.25
    ts, ids, xs, ys = [], [], [], []
    for k in range(n):
        w = rng.uniform(-0.5, 0.5)
        v = rng.uniform(0.0, 1.5)
        th = rng.uniform(0, 2 * np.pi) + w * t
        x = np.cumsum(v * np.cos(th) * 0.25) + rng.normal(0, noise, rows)
        y = np.cumsum(v * np.sin(th) * 0.25) + rng.normal(0, noise, rows)
        ts.append(t)
        ids += [k] * rows
        xs.append(x)
        ys.append(y)
    return table_from_arrays(np.concatenate(ts), ids, np.concatenate(xs), np.concatenate(ys))


def test_default_kind_is_the_imm_bank() -> None:
    pr = make_predictor(PredictorParams())
    assert isinstance(pr, BankPredictor) and len(pr.members) >= 2


def test_online_calls_equal_the_table() -> None:
    rng = np.random.default_rng(4)
    tab = curvy(rng, 12, 30, 0.08)
    pr = make_predictor(PredictorParams())
    assert isinstance(pr, BankPredictor)
    xy_t, sg_t = pr.table_spread(tab)
    online = make_predictor(PredictorParams())
    assert isinstance(online, BankPredictor)
    got = np.full((len(tab), 2), np.nan)
    sg = np.full(len(tab), np.nan)
    codes = sorted(set(tab.code.tolist()))
    for f in range(30):
        hs, rows = [], []
        for c in codes:
            r = np.flatnonzero(tab.code == c)[: f + 1]
            hs.append(History(t=tab.t[r], x=tab.x[r], y=tab.y[r], key=c))
            rows.append(r[-1])
        a, b = online.predict_spread(hs)
        got[rows], sg[rows] = a, b
    assert np.allclose(got, xy_t, atol=1e-9) and np.allclose(sg, sg_t, atol=1e-9)
    # a cold predictor on one whole history gives the same last forecast
    r = np.flatnonzero(tab.code == codes[3])
    cold = make_predictor(PredictorParams()).predict([History(t=tab.t[r], x=tab.x[r], y=tab.y[r])])
    assert np.allclose(cold[0], xy_t[r[-1]], atol=1e-9)


def test_spread_grows_with_noise() -> None:
    pr = make_predictor(PredictorParams())
    assert pr is not None
    sig = []
    for noise in (0.0, 0.05, 0.15):
        s = spread_table(pr, curvy(np.random.default_rng(5), 20, 24, noise))
        assert s is not None and (s > 0).all()
        sig.append(float(np.median(s)))
    assert sig[0] < sig[1] < sig[2]


def test_spread_is_calibrated_on_real_validation() -> None:
    """About 95 % of the real validation errors lie within 2.45 sigma_m (tuned on training
    people only), in every noise condition."""
    pr = make_predictor(PredictorParams())
    assert pr is not None
    for name, tab in validation_tables().items():
        t1, _ = targets_of(tab)
        err = euclidean_errors(np.asarray(pr.predict_table(tab)), t1)  # type: ignore[attr-defined]
        s = spread_table(pr, tab)
        assert s is not None
        cover = float(np.mean(err <= SIGMA_95 * s[np.isfinite(t1).all(axis=1)]))
        assert 0.88 <= cover <= 0.995, (name, cover)
