"""Prediction figures for ``python -m pipeline bench``: online cost per frame, training time."""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np

from pipeline.predict.api import make_predictor
from pipeline.predict.params import PredictorParams
from pipeline.predict.types import History, Predictor


def frame_cost_ms(
    predictor: Predictor, n_tracks: int = 50, frames: int = 80, warmup: int = 16, seed: int = 7
) -> tuple[float, float]:
    """Median (CPU ms, wall ms) of one ``predict`` call for ``n_tracks`` tracks in one frame.

    CPU time is the calling thread's (torch runs with 1 thread in it), so it does not count
    time the process waits for a core on a shared machine; wall time does.

    The tracks walk noisy straight lines at 4 Hz and the histories grow by one row per frame
    (capped at 64 rows, as the runner does), so the figure is the steady online cost.
    """
    rng = np.random.default_rng(seed)
    x0 = rng.uniform(-3, 3, n_tracks)
    y0 = rng.uniform(0.5, 3.5, n_tracks)
    v = rng.uniform(-1.5, 1.5, (n_tracks, 2))
    times = []
    cpu = []
    for f in range(frames):
        a = max(0, f - 63)
        t = 0.25 * np.arange(a, f + 1, dtype=np.float64)
        hs = []
        for k in range(n_tracks):
            r = np.random.default_rng(seed * 1000 + k)
            noise = r.normal(0, 0.05, (f + 1, 2))[a:]
            hs.append(
                History(
                    t=t,
                    x=x0[k] + v[k, 0] * t + noise[:, 0],
                    y=y0[k] + v[k, 1] * t + noise[:, 1],
                    vx=np.full(t.shape[0], v[k, 0]),
                    vy=np.full(t.shape[0], v[k, 1]),
                    key=k,
                )
            )
        c0 = time.thread_time()
        t0 = time.perf_counter()
        predictor.predict(hs)
        dt = time.perf_counter() - t0
        dc = time.thread_time() - c0
        if f >= warmup:
            times.append(dt)
            cpu.append(dc)
    return float(np.median(cpu) * 1e3), float(np.median(times) * 1e3)


def bench(args: argparse.Namespace) -> dict[str, Any]:
    """``predict_ms_50_tracks`` (CPU ms; wall ms beside) per predictor (``..._default``: the
    default kind's, the figure with the 2 ms budget), and the shipped LSTM's training time as
    recorded in its checkpoint (not retrained here)."""
    out: dict[str, Any] = {}
    ms: dict[str, float] = {}
    wall: dict[str, float] = {}
    seed = int(getattr(args, "seed", 7))
    for kind in ("cv", "kalman", "imm", "lstm", "lstm_dissertation"):
        pr = make_predictor(PredictorParams(kind=kind))  # type: ignore[arg-type]
        assert pr is not None
        c, w = frame_cost_ms(pr, seed=seed)
        ms[kind] = round(c, 3)
        wall[kind] = round(w, 3)
        if kind == "lstm":
            meta = getattr(pr, "meta", {})
            tr = meta.get("training", {})
            if "train_time_s" in tr:
                out["lstm_default_train_time_s"] = tr["train_time_s"]
                out["lstm_default_train_rows"] = meta.get("data", {}).get("train", {}).get("rows")
    out["predict_ms_50_tracks"] = ms
    out["predict_wall_ms_50_tracks"] = wall
    out["predictor_default"] = PredictorParams().kind
    out["predict_ms_50_tracks_default"] = ms[PredictorParams().kind]
    return out
