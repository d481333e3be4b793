"""The LSTM predictor's de-normalisation with known weights: a model whose LSTM weights are all
zero and whose head is a known bias outputs that bias at every step, so the forecast is exactly
the last position plus bias x ``v_scale`` x ``horizon_s`` (plus, with the residual head, the
last velocity x ``horizon_s``). Independent of the shipped model: retraining it changes nothing
here, while a scale error in any path (cold, warm, whole-table) fails."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pipeline.predict.dataset import table_from_arrays
from pipeline.predict.lstm import Arch, DisplacementLSTM, LSTMPredictor, Norm
from pipeline.predict.types import History
from tests.predict.synth import straight

BIAS = (0.2, -0.1)  # normalised displacement the head outputs


def known_lstm(norm: Norm, residual: bool) -> LSTMPredictor:
    """A 1-layer LSTM with every weight and bias zero and a head that outputs ``BIAS``."""
    model = DisplacementLSTM(Arch(hidden=8, layers=1, dropout=0.0, residual=residual))
    with torch.no_grad():
        for prm in model.parameters():
            prm.zero_()
        model.head.bias.copy_(torch.tensor(BIAS))
    return LSTMPredictor(model, norm)


def expected(norm: Norm, x: float, y: float, vx: float, vy: float, residual: bool) -> np.ndarray:
    """The known answer (m): last position + BIAS * v_scale * horizon [+ v * horizon]."""
    scale = norm.v_scale * norm.horizon_s  # metres per unit of normalised displacement
    dx, dy = BIAS[0] * scale, BIAS[1] * scale
    if residual:  # the head adds the row's normalised velocity input, v / v_scale
        dx += vx * norm.horizon_s
        dy += vy * norm.horizon_s
    return np.array([x + dx, y + dy])


@pytest.mark.parametrize("residual", [False, True], ids=["plain", "residual"])
@pytest.mark.parametrize("v_scale", [2.5, 2.0])
def test_forecast_is_last_position_plus_the_known_displacement(residual: bool, v_scale: float) -> None:
    norm = Norm(v_scale=v_scale)
    vx, vy = 1.0, 0.2
    t, x, y = straight(n=12, x0=-1.0, y0=2.0, vx=vx, vy=vy)
    v = (np.full(12, vx), np.full(12, vy))
    pred = known_lstm(norm, residual)
    # cold: the whole history at once
    cold = pred.predict([History(t=t[:11], x=x[:11], y=y[:11], vx=v[0][:11], vy=v[1][:11], key=1)])[0]
    np.testing.assert_allclose(cold, expected(norm, x[10], y[10], vx, vy, residual), rtol=0, atol=1e-5)
    # warm: the same track one row later (one cached LSTM step)
    warm = pred.predict([History(t=t, x=x, y=y, vx=v[0], vy=v[1], key=1)])[0]
    np.testing.assert_allclose(warm, expected(norm, x[11], y[11], vx, vy, residual), rtol=0, atol=1e-5)
    # whole table (offline, what evaluation and training use): every row
    table = table_from_arrays(t, [1] * len(t), x, y, np.full(12, vx), np.full(12, vy))
    rows = pred.predict_table(table)
    want = np.array([expected(norm, x[k], y[k], vx, vy, residual) for k in range(12)])
    np.testing.assert_allclose(rows, want, rtol=0, atol=1e-5)


def test_known_answer_in_metres() -> None:
    """The same rule written out for the default normalisation (v_scale 2.5 m/s, horizon 1 s):
    the plain head's (0.2, -0.1) is (0.5, -0.25) m ahead of the last point."""
    norm = Norm()
    assert (norm.v_scale, norm.horizon_s) == (2.5, 1.0)
    pred = known_lstm(norm, residual=False)
    t, x, y = straight(n=6, x0=0.0, y0=3.0, vx=0.0, vy=0.0)
    got = pred.predict([History(t=t, x=x, y=y)])[0]
    np.testing.assert_allclose(got, [0.5, 2.75], rtol=0, atol=1e-6)
