"""Prediction metrics: one global RMSE (m) and the hit rate (<= 0.30 m) over labelled rows."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

HIT_RADIUS_M = 0.30


def euclidean_errors(pred: NDArray[np.float64], target: NDArray[np.float64]) -> NDArray[np.float64]:
    """(M,) Euclidean errors (m) of the rows whose target is finite.

    pred, target: (N, 2) positions in metres; rows with a NaN target are unlabelled and skipped.
    A labelled row with a non-finite prediction is an error (ValueError).
    """
    pred = np.asarray(pred, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    if pred.shape != target.shape or pred.ndim != 2 or pred.shape[1] != 2:
        raise ValueError(f"pred {pred.shape} and target {target.shape} must both be (N, 2)")
    lab = np.isfinite(target).all(axis=1)
    if not np.isfinite(pred[lab]).all():
        raise ValueError("non-finite prediction on a labelled row")
    return np.asarray(np.hypot(*(pred[lab] - target[lab]).T), dtype=np.float64)


def rmse(err: NDArray[np.float64]) -> float:
    """Root of the mean squared Euclidean error (m); NaN when there are no rows."""
    return float(np.sqrt(np.mean(np.square(err)))) if err.shape[0] else float("nan")


def hit_rate(err: NDArray[np.float64], radius_m: float = HIT_RADIUS_M) -> float:
    """Share of rows with error <= radius_m; NaN when there are no rows."""
    return float(np.mean(err <= radius_m)) if err.shape[0] else float("nan")


def summarize(err: NDArray[np.float64], radius_m: float = HIT_RADIUS_M) -> dict[str, float | int]:
    """{rmse_m, hit_rate, hits, n, median_m, p90_m} of Euclidean errors (m)."""
    n = int(err.shape[0])
    return {
        "rmse_m": rmse(err),
        "hit_rate": hit_rate(err, radius_m),
        "hits": int(np.sum(err <= radius_m)),
        "n": n,
        "median_m": float(np.median(err)) if n else float("nan"),
        "p90_m": float(np.percentile(err, 90)) if n else float("nan"),
    }
