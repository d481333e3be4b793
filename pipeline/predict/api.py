"""Construction of predictors and whole-table (causal, per row) prediction."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from pipeline.predict.cv import ConstantVelocityPredictor, StayPutPredictor
from pipeline.predict.dataset import TrackTable, segment_starts
from pipeline.predict.kalman import KalmanPredictor
from pipeline.predict.params import PredictorParams
from pipeline.predict.types import History, Predictor

KINDS = ("imm", "lstm", "lstm_dissertation", "cv", "kalman", "stay")


def make_predictor(params: PredictorParams) -> Predictor | None:
    """The predictor ``params.kind`` names (None for "none").

    lstm loads ``params.model_path`` or, when it is None, the default model shipped in the
    package. The LSTM's horizon comes from its checkpoint and must match ``params.horizon_s``.
    """
    if params.kind == "none":
        return None
    if params.kind == "cv":
        return ConstantVelocityPredictor(params.horizon_s, params.max_gap_s)
    if params.kind == "stay":
        return StayPutPredictor(params.horizon_s)
    if params.kind == "imm":
        from pipeline.predict.bank import BankPredictor
        from pipeline.predict.imm import IMMSettings

        i = params.imm
        members = [IMMSettings(**m.model_dump(), reset_gap_s=params.kalman_reset_gap_s) for m in i.members]
        return BankPredictor(params.horizon_s, members, forget=i.forget, spread_scale=i.spread_scale)
    if params.kind == "lstm_dissertation":
        from pipeline.predict.lstm_dissertation import DissertationLSTMPredictor

        if abs(params.horizon_s - 1.0) > 1e-9:
            raise ValueError(f"lstm_dissertation forecasts 1.0 s ahead, params ask for {params.horizon_s} s")
        return DissertationLSTMPredictor.load(params.model_path, max_gap_s=params.max_gap_s)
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
    """A kind of `KINDS` | a checkpoint path -> predictor (CLI helper, the value
    of ``--model``; ``params``: the other predictor settings). ``none`` is refused: the
    commands taking ``--model`` need a predictor."""
    p = params or PredictorParams()
    if name == "none":
        raise ValueError(
            f"--model none: this command needs a predictor; expected one of {', '.join(KINDS)} "
            "or the path of a model checkpoint (.pt)"
        )
    if name in KINDS:
        pr = make_predictor(p.model_copy(update={"kind": name}))
    else:
        if not Path(name).is_file():
            raise ValueError(
                f"--model {name}: not one of {', '.join(KINDS)} nor an existing model file (.pt; "
                "relative paths are resolved from the working directory)"
            )
        kind = "lstm"
        if name.endswith(".pt"):
            import torch

            try:
                ck = torch.load(name, map_location="cpu", weights_only=True)
                if isinstance(ck, dict) and str(ck.get("format", "")).startswith("echotrack-lstm-dissertation"):
                    kind = "lstm_dissertation"
            except Exception:  # noqa: BLE001 - the lstm loader reports unreadable files
                pass
        pr = make_predictor(p.model_copy(update={"kind": kind, "model_path": name}))
    assert pr is not None
    return pr


def spread_table(predictor: Predictor, table: TrackTable) -> NDArray[np.float64] | None:
    """(N,) sigma_m of every row's causal forecast (m, per-axis 1-sigma), or None when the
    predictor has no spread."""
    fast = getattr(predictor, "table_spread", None)
    if fast is None:
        return None
    return np.asarray(fast(table)[1], dtype=np.float64)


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
