"""Tune the filters' noise settings on real motion: ``python -m pipeline.predict.tune_filters``.

Objective: the mean RMSE (1 s horizon) over the real-trajectory conditions (clean, 0.05 / 0.10
/ 0.15 m noise, 20 % dropped frames with 0.10 m noise) of the UCY *training* people
(`pipeline.predict.realdata.tuning_tables`); the validation people, on which
``evaluate-prediction`` reports, are never used. ``kalman``: a grid over accel_std x meas_std;
``imm``: coordinate descent over its settings from the current defaults (a few passes over a
multiplicative step set). ``imm``'s spread_scale is then set so that 95 % of the tuning rows'
errors lie within 2.45 sigma_m. Prints the settings to put into `PredictorParams`.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Mapping
from dataclasses import asdict, replace

import numpy as np

from pipeline.metrics.prediction import euclidean_errors, rmse
from pipeline.predict.bank import IMMPredictor
from pipeline.predict.dataset import TrackTable, targets_of
from pipeline.predict.imm import SIGMA_95, IMMSettings
from pipeline.predict.kalman import KalmanPredictor
from pipeline.predict.realdata import tuning_tables

KF_ACCEL = (0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 4.0)
KF_MEAS = (0.02, 0.05, 0.08, 0.1, 0.15, 0.2)
IMM_FIELDS = ("accel_std", "meas_std", "stand_std", "start_vel_std", "rate_stop", "rate_start")
STEPS = (0.5, 0.75, 1.33, 2.0)


def mean_rmse(pred_of: object, tables: Mapping[str, TrackTable]) -> float:
    """Mean over the tables of the RMSE (m) of ``pred_of(table) -> (N, 2)``."""
    out = []
    for tab in tables.values():
        t1, _ = targets_of(tab, label="auto")
        out.append(rmse(euclidean_errors(pred_of(tab), t1)))  # type: ignore[operator]
    return float(np.mean(out))


def tune_kalman(tables: Mapping[str, TrackTable]) -> tuple[dict[str, float], float]:
    best: tuple[float, dict[str, float]] = (np.inf, {})
    for a in KF_ACCEL:
        for m in KF_MEAS:
            r = mean_rmse(KalmanPredictor(1.0, accel_std=a, meas_std=m).predict_table, tables)
            if r < best[0]:
                best = (r, {"accel_std": a, "meas_std": m})
    return best[1], best[0]


def tune_imm(tables: Mapping[str, TrackTable], start: IMMSettings, passes: int = 3) -> tuple[IMMSettings, float]:
    cur = start
    best = mean_rmse(IMMPredictor(1.0, cur).predict_table, tables)
    for _ in range(passes):
        improved = False
        for f in IMM_FIELDS:
            for st in STEPS:
                cand = replace(cur, **{f: getattr(cur, f) * st})
                r = mean_rmse(IMMPredictor(1.0, cand).predict_table, tables)
                if r < best - 1e-5:
                    cur, best, improved = cand, r, True
        if not improved:
            break
    return cur, best


def calibrate_spread(tables: Mapping[str, TrackTable], s: IMMSettings, coverage: float = 0.95) -> float:
    """spread_scale that puts ``coverage`` of the pooled errors within 2.45 sigma_m."""
    ratios = []
    pr = IMMPredictor(1.0, replace(s, spread_scale=1.0))
    for tab in tables.values():
        t1, _ = targets_of(tab, label="auto")
        xy, sg = pr.table_spread(tab)
        lab = np.isfinite(t1).all(axis=1)
        ratios.append(np.hypot(*(xy[lab] - t1[lab]).T) / (SIGMA_95 * sg[lab]))
    return float(np.quantile(np.concatenate(ratios), coverage))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--passes", type=int, default=3)
    args = ap.parse_args(argv)
    tables = tuning_tables(args.seed)
    kf, kr = tune_kalman(tables)
    print(f"kalman: {kf} mean RMSE {kr:.4f} m", flush=True)
    s, r = tune_imm(tables, IMMSettings(), args.passes)
    scale = calibrate_spread(tables, s)
    s = replace(s, spread_scale=round(scale, 3))
    print(f"imm: mean RMSE {r:.4f} m")
    print(json.dumps({"kalman": kf, "imm": {k: round(v, 4) for k, v in asdict(s).items()}}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
