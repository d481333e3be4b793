"""The predict stage as a pure step, and online predictors that never mix two tracks up."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pipeline.predict.cv import ConstantVelocityPredictor
from pipeline.predict.kalman import KalmanPredictor
from pipeline.predict.lstm import Arch, DisplacementLSTM, LSTMPredictor, Norm
from pipeline.predict.step import init_predict_state, predict_step
from pipeline.predict.types import History, Predictor
from pipeline.track.types import Track


def _lstm(seed: int) -> LSTMPredictor:
    torch.manual_seed(seed)
    return LSTMPredictor(DisplacementLSTM(Arch(hidden=16, layers=2, residual=False)), Norm())


def _fresh(kind: str) -> Predictor:
    if kind == "cv":
        return ConstantVelocityPredictor()
    if kind == "kalman":
        return KalmanPredictor()
    return _lstm(5)


KINDS = ("cv", "kalman", "lstm")


@pytest.mark.parametrize("kind", ["kalman", "lstm"])
@pytest.mark.parametrize("keyed", [True, False])
def test_two_tracks_whose_last_rows_coincide_keep_their_own_forecasts(kind: str, keyed: bool) -> None:
    """Two tracks reporting the same merged detection (same t, x, y) after opposite motion:
    batched online forecasts equal each track's forecast from a fresh predictor."""
    t = 0.25 * np.arange(8)
    xa = -1.0 + 0.5 * t  # walks right ...
    xb = 1.0 - 0.5 * t  # ... walks left
    xa[-1] = xb[-1] = 0.0  # both end on the same detection
    y = np.full(8, 2.0)
    pred = _fresh(kind)
    for n in range(1, 9):
        hs = [
            History(t=t[:n], x=xa[:n], y=y[:n], key=1 if keyed else None),
            History(t=t[:n], x=xb[:n], y=y[:n], key=2 if keyed else None),
        ]
        got = pred.predict(hs)
    want = np.array([_fresh(kind).predict([h])[0] for h in hs])
    np.testing.assert_allclose(got, want, atol=1e-5)
    assert np.hypot(*(got[0] - got[1])) > 1e-3  # two answers, not one shared state
    if kind == "kalman":
        assert got[0, 0] > 0.05 and got[1, 0] < -0.05  # each continues its own way


def _track(tid: int, t: float, x: float, y: float, vx: float, status: str = "confirmed") -> Track:
    return Track(id=tid, t=t, x=x, y=y, vx=vx, vy=0.0, status=status, hits=3, misses=0)  # type: ignore[arg-type]


def _script() -> list[tuple[Track, ...]]:
    """Two tracks that meet on one point, one coasting frame, then track 2 dies and 3 is born."""
    frames: list[tuple[Track, ...]] = []
    for k in range(12):
        t = 0.25 * k
        a = _track(1, t, -1.0 + 0.5 * t, 2.0, 0.5, "coasting" if k == 6 else "confirmed")
        b = _track(2, t, 1.0 - 0.5 * t, 2.0, -0.5)
        if k == 4:  # the merged detection: both tracks report the same point
            b = _track(2, t, a.x, a.y, -0.5)
        frames.append((a, b) if k < 9 else (a, _track(3, t, 0.5, 3.0, 0.0)))
    return frames


@pytest.mark.parametrize(("kind", "history_len"), [(k, 64) for k in KINDS] + [("cv", 5)])
def test_predict_step_is_pure_and_matches_fresh_predictors(kind: str, history_len: int) -> None:
    """Within the window the online forecasts equal a cold start on the same history; past it
    (5 rows) only the stateless cv does: kalman and lstm carry on from their track's state
    (pipeline/predict/step.py)."""
    pred = _fresh(kind)
    state = init_predict_state(history_len=history_len)
    for tracks in _script():
        before = dict(state.histories)
        new, out = predict_step(state, tracks, pred)
        assert dict(state.histories) == before  # the old state is untouched
        hit = [tr for tr in tracks if tr.status == "confirmed"]
        assert sorted(out) == sorted(tr.id for tr in hit)  # coasting tracks get no forecast
        assert set(new.histories) == {tr.id for tr in tracks}  # dead tracks are dropped
        for tr in hit:
            h = new.histories[tr.id]
            assert h.key == tr.id and h.t[-1] == tr.t and len(h.t) <= history_len
            assert not h.t.flags.writeable
            want = _fresh(kind).predict([h])[0]
            np.testing.assert_allclose([out[tr.id].x, out[tr.id].y], want, atol=1e-5)
        state = new
    # track 1's hit rows (the coasting frame 6 added none), the latest 5 with the short window
    want_t = 0.25 * np.array([0, 1, 2, 3, 4, 5, 7, 8, 9, 10, 11])
    np.testing.assert_allclose(state.histories[1].t, want_t[-history_len:])


def test_predict_step_without_predictor_keeps_histories_only() -> None:
    state = init_predict_state()
    state, out = predict_step(state, (_track(1, 0.0, 0.0, 2.0, 0.5),), None)
    assert out == {} and list(state.histories) == [1]
    with pytest.raises(ValueError, match="history_len must be >= 2"):
        init_predict_state(1)
