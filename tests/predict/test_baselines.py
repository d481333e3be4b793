"""cv and kalman baselines: known answers on a straight constant-speed line."""

from __future__ import annotations

import numpy as np

from pipeline.predict.api import make_predictor
from pipeline.predict.cv import ConstantVelocityPredictor
from pipeline.predict.kalman import KalmanPredictor
from pipeline.predict.params import PredictorParams
from pipeline.predict.types import History
from tests.predict.synth import straight


def test_cv_exact_on_straight_line_with_and_without_velocity() -> None:
    t, x, y = straight(n=10, vx=1.2, vy=-0.4)
    cv = ConstantVelocityPredictor()
    with_v = History(t=t, x=x, y=y, vx=np.full(10, 1.2), vy=np.full(10, -0.4))
    without_v = History(t=t, x=x, y=y)
    out = cv.predict([with_v, without_v])
    want = np.array([x[-1] + 1.2, y[-1] - 0.4])
    np.testing.assert_allclose(out, [want, want], atol=1e-12)


def test_cv_uses_no_difference_across_a_gap() -> None:
    # last step is a 1 s gap: no backward difference across it, so v = 0
    t = np.array([0.0, 0.25, 1.25])
    h = History(t=t, x=np.array([0.0, 0.25, 5.0]), y=np.zeros(3))
    np.testing.assert_allclose(ConstantVelocityPredictor().predict([h]), [[5.0, 0.0]])


def test_kalman_converges_on_straight_line() -> None:
    t, x, y = straight(n=60, vx=1.0, vy=0.5)
    kf = KalmanPredictor(accel_std=0.5, meas_std=0.1)
    errs = []
    for n in (1, 2, 5, 20, 60):
        h = History(t=t[:n], x=x[:n], y=y[:n])
        p = kf.predict([h])[0]
        errs.append(float(np.hypot(p[0] - (x[n - 1] + 1.0), p[1] - (y[n - 1] + 0.5))))
    assert errs[0] == np.hypot(1.0, 0.5)  # one row: no velocity knowledge yet
    assert errs == sorted(errs, reverse=True)
    assert errs[-1] < 1e-3


def test_kalman_cache_gives_same_answer_as_cold_start() -> None:
    t, x, y = straight(n=30)
    rng = np.random.default_rng(1)
    x = x + rng.normal(0, 0.05, 30)
    warm = KalmanPredictor()
    for n in range(1, 31):
        a = warm.predict([History(t=t[:n], x=x[:n], y=y[:n])])
    b = KalmanPredictor().predict([History(t=t, x=x, y=y)])
    np.testing.assert_allclose(a, b, atol=1e-12)


def test_make_predictor_kinds() -> None:
    assert make_predictor(PredictorParams(kind="none")) is None
    for kind in ("cv", "kalman", "lstm"):
        p = make_predictor(PredictorParams(kind=kind))
        assert p is not None and p.name == kind and p.horizon_s == 1.0


def test_batched_online_baselines_match_whole_table() -> None:
    """Many tracks per call, one row more per call (the runner's pattern), with and without
    source velocities: cv and kalman online equal their whole-table forecasts."""
    rng = np.random.default_rng(3)
    n_tr, n = 6, 20
    t = 0.25 * np.arange(n, dtype=np.float64)
    xs = [0.3 * k + 0.8 * t + rng.normal(0, 0.05, n) for k in range(n_tr)]
    ys = [2.0 - 0.4 * t + rng.normal(0, 0.05, n) for _ in range(n_tr)]
    vxs = [np.full(n, 0.8) for _ in range(n_tr)]
    for with_v in (False, True):
        for pred in (ConstantVelocityPredictor(), KalmanPredictor()):
            online = np.empty((n_tr, n, 2))
            for k in range(n):
                hs = [
                    History(
                        t=t[: k + 1], x=xs[j][: k + 1], y=ys[j][: k + 1],
                        vx=vxs[j][: k + 1] if with_v else None,
                        vy=np.full(k + 1, -0.4) if with_v else None,
                    )
                    for j in range(n_tr)
                ]
                online[:, k] = pred.predict(hs)
            for j in range(n_tr):
                whole = [  # a fresh predictor per row: a cold start over the whole history
                    type(pred)(horizon_s=1.0).predict([History(
                        t=t[: k + 1], x=xs[j][: k + 1], y=ys[j][: k + 1],
                        vx=vxs[j][: k + 1] if with_v else None,
                        vy=np.full(k + 1, -0.4) if with_v else None,
                    )])[0]
                    for k in range(n)
                ]
                np.testing.assert_allclose(online[j], np.array(whole), atol=1e-12)
