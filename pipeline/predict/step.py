"""The prediction stage as a pure per-frame step: ``predict_step(state, tracks, predictor)``.

`PredictState` holds each live track's recent history (what the predictor sees); the step adds
this frame's confirmed (hit) rows, drops tracks the tracker no longer reports, and asks the
predictor for every hit track's +horizon position. Coasting tracks keep their history but get
no forecast and no row (their position is the tracker's guess, not an observation).

The predictors remember internal states between calls (`pipeline.predict.cache`), keyed by
track ID and row, to avoid re-running whole histories; while a track has at most
``history_len`` rows their answers equal a fresh predictor's on the same history (tested).
Past that, the window bounds what a cold start sees (e.g. after a restart), while `kalman` and
`lstm` carry on from the state they reached over the track's whole life, so their forecasts
then differ slightly from a cold start on the window.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np
from numpy.typing import NDArray

from pipeline.predict.types import History, Predictor
from pipeline.track.types import Track
from pipeline.types import Prediction

DEFAULT_HISTORY_LEN = 64


def _frozen(a: NDArray[np.float64]) -> NDArray[np.float64]:
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class PredictState:
    """Per-track histories for the predictor.

    histories: track ID -> `History` (key = the ID; read-only arrays, oldest first, at most
    ``history_len`` rows: t (N,) s, x, y (N,) m, vx, vy (N,) m/s of the tracker's estimate).
    """

    histories: Mapping[int, History] = field(default_factory=lambda: MappingProxyType({}))
    history_len: int = DEFAULT_HISTORY_LEN


def init_predict_state(history_len: int = DEFAULT_HISTORY_LEN) -> PredictState:
    """An empty state keeping at most ``history_len`` rows per track (>= 2)."""
    if history_len < 2:
        raise ValueError(f"history_len must be >= 2 rows (got {history_len})")
    return PredictState(MappingProxyType({}), history_len)


def _extend(h: History | None, tr: Track, keep: int) -> History:
    row = (tr.t, tr.x, tr.y, tr.vx, tr.vy)
    if h is None:
        arrays = [np.array([v], dtype=np.float64) for v in row]
    else:
        old = (h.t, h.x, h.y, h.vx, h.vy)
        arrays = [np.append(a if a is not None else np.zeros(0), v)[-keep:] for a, v in zip(old, row, strict=True)]
    t, x, y, vx, vy = (_frozen(a) for a in arrays)
    return History(t=t, x=x, y=y, vx=vx, vy=vy, key=tr.id)


def predict_step(
    state: PredictState, tracks: tuple[Track, ...], predictor: Predictor | None
) -> tuple[PredictState, dict[int, Prediction]]:
    """Add this frame's hit tracks to their histories and forecast them.

    tracks: the tracker's confirmed tracks of the frame (status "confirmed" = hit, "coasting" =
    missed); predictor: None = histories only, no forecasts. Returns the new state and one
    `Prediction` per hit track ID (empty without a predictor or without hit tracks); its
    ``sigma_m`` comes from the predictor's ``predict_spread`` when it has one.
    """
    live = {tr.id for tr in tracks}
    hists: dict[int, History] = {k: h for k, h in state.histories.items() if k in live}
    hit = [tr for tr in tracks if tr.status == "confirmed"]
    for tr in hit:
        hists[tr.id] = _extend(hists.get(tr.id), tr, state.history_len)
    new = PredictState(MappingProxyType(hists), state.history_len)
    if predictor is None or not hit:
        return new, {}
    hs = [hists[tr.id] for tr in hit]
    spread = getattr(predictor, "predict_spread", None)
    sig: list[float | None]
    if spread is not None:
        xy, sg = spread(hs)
        sig = [float(v) for v in sg.tolist()]
    else:
        xy = predictor.predict(hs)
        sig = [None] * len(hit)
    h = predictor.horizon_s
    return new, {
        tr.id: Prediction(track_id=tr.id, x=float(xy[i, 0]), y=float(xy[i, 1]), horizon_s=h, sigma_m=sig[i])
        for i, tr in enumerate(hit)
    }
