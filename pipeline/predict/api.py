"""Construction of predictors and whole-table (causal, per row) prediction."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from pipeline.predict.cv import ConstantVelocityPredictor
from pipeline.predict.dataset import TrackTable, segment_starts
from pipeline.predict.kalman import KalmanPredictor
from pipeline.predict.params import PredictorParams
from pipeline.predict.types import History, Predictor

KINDS = ("lstm", "cv", "kalman")


def make_predictor(params: PredictorParams) -> Predictor | None:
    """The predictor ``params.kind`` names (None for "none").

    lstm loads ``params.model_path`` or, when it is None, the default model shipped in the
    package. The LSTM's horizon comes from its checkpoint and must match ``params.horizon_s``.
    """
    if params.kind == "none":
        return None
    if params.kind == "cv":
        return ConstantVelocityPredictor(params.horizon_s, params.max_gap_s)
    if params.kind == "kalman":
        return KalmanPredictor(
            params.horizon_s,
            accel_std=params.kalman_accel_std,
            meas_std=params.kalman_meas_std,
            reset_gap_s=params.kalman_reset_gap_s,
        )
    if params.kind == "lstm":
        from pipeline.predict.lstm import LSTMPredictor

        pred = LSTMPredictor.load(params.model_path)
        if abs(pred.horizon_s - params.horizon_s) > 1e-9:
            raise ValueError(
                f"model {params.model_path or 'default'} forecasts {pred.horizon_s} s ahead, "
                f"params ask for {params.horizon_s} s"
            )
        if abs(pred.max_gap_s - params.max_gap_s) > 1e-9:
            raise ValueError(
                f"model {params.model_path or 'default'} was trained with time gaps at steps > "
                f"{pred.max_gap_s} s and uses that; params ask for max_gap_s {params.max_gap_s} s "
                f"(set predictor.max_gap_s to {pred.max_gap_s})"
            )
        return pred
    raise ValueError(f"unknown predictor kind {params.kind!r}")


def predictor_from_name(name: str, params: PredictorParams | None = None) -> Predictor:
    """``lstm`` | ``cv`` | ``kalman`` | a checkpoint path -> predictor (CLI helper, the value
    of ``--model``; ``params``: the other predictor settings). ``none`` is refused: the
    commands taking ``--model`` need a predictor."""
    p = params or PredictorParams()
    if name == "none":
        raise ValueError(
            "--model none: this command needs a predictor; expected lstm, cv, kalman or the "
            "path of a model checkpoint (.pt)"
        )
    if name in KINDS:
        pr = make_predictor(p.model_copy(update={"kind": name}))
    else:
        if not Path(name).is_file():
            raise ValueError(
                f"--model {name}: not lstm, cv, kalman or an existing model file (.pt; relative "
                "paths are resolved from the working directory)"
            )
        pr = make_predictor(p.model_copy(update={"kind": "lstm", "model_path": name}))
    assert pr is not None
    return pr


def predict_table(predictor: Predictor, table: TrackTable) -> NDArray[np.float64]:
    """(N, 2) causal forecast of every row of ``table`` from its id's history up to that row.

    Uses the predictor's own ``predict_table`` when it has one (same results, much faster),
    else calls ``predict`` on each row's history.
    """
    fast = getattr(predictor, "predict_table", None)
    if fast is not None:
        return np.asarray(fast(table), dtype=np.float64)
    out = np.empty((len(table), 2))
    new_id = segment_starts(table.code, table.t, np.inf)
    a = 0
    for k in range(len(table)):
        if new_id[k]:
            a = k
        sl = slice(a, k + 1)
        h = History(
            t=table.t[sl],
            x=table.x[sl],
            y=table.y[sl],
            vx=None if table.vx is None else table.vx[sl],
            vy=None if table.vy is None else table.vy[sl],
        )
        out[k] = predictor.predict([h])[0]
    return out
