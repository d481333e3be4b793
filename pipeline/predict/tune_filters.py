"""Tune the filters' noise settings on real motion: ``python -m pipeline.predict.tune_filters``.

Objective: the mean RMSE (1 s horizon) over the real-trajectory conditions (clean, 0.05 / 0.10
/ 0.15 m noise, 20 % dropped frames with 0.10 m noise) of the UCY *training* people
(`pipeline.predict.realdata.tuning_tables`); the validation people, on which
``evaluate-prediction`` reports, are never used.

- ``kalman``: a grid over accel_std x meas_std (`KF_ACCEL` x `KF_MEAS`).
- ``imm`` (the bank, `pipeline.predict.bank`): (1) one IMM filter tuned by coordinate descent
  (one pass of `STEPS` over its settings) from `IMMSettings`' defaults; (2) from it, one
  member per noise level (clean, 0.05, 0.10, 0.15 m), each tuned (2 passes) on its own
  condition starting with meas_std at that level, plus a heavy-smoothing member (meas_std
  0.3 m, accel_std 0.2 m/s^2); (3) the members tuned jointly as a bank (2 passes, each
  member's settings x 0.7 / x 1.4); (4) every member's rate_start halved until a standing
  person with 0.05 m noise is forecast within 0.10 m on >= 98 % of the rows with 1 s of
  history (the issue's tolerance is 95 %; this costs about 0.3 % of mean RMSE); (5)
  spread_scale set so that 95 % of the tuning rows' errors lie within 2.45 sigma_m.

Prints the settings that `pipeline.predict.params` holds (IMM_MEMBERS, the kalman defaults).
Deterministic; runs about 20 min on one core.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Mapping
from dataclasses import replace

import numpy as np

from pipeline.metrics.prediction import euclidean_errors, rmse
from pipeline.predict.bank import BankPredictor, IMMPredictor
from pipeline.predict.dataset import TrackTable, table_from_arrays, targets_of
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


def bank_rmse(members: list[IMMSettings], tables: Mapping[str, TrackTable]) -> float:
    return mean_rmse(BankPredictor(1.0, members).predict_table, tables)


def tune_bank(tables: Mapping[str, TrackTable], members: list[IMMSettings], passes: int = 2) -> tuple[list[IMMSettings], float]:
    """Per-member, per-setting coordinate descent of the whole bank (steps x 0.7, x 1.4)."""
    best = bank_rmse(members, tables)
    for _ in range(passes):
        for j in range(len(members)):
            for f in IMM_FIELDS:
                for st in (0.7, 1.4):
                    cand = list(members)
                    cand[j] = replace(members[j], **{f: getattr(members[j], f) * st})
                    r = bank_rmse(cand, tables)
                    if r < best - 1e-5:
                        members, best = cand, r
    return members, best


def standing_ok(members: list[IMMSettings], seed: int = 5) -> float:
    """Share of the rows with >= 1 s of history of 300 standing people (0.05 m noise, 8 s at
    4 Hz) forecast within 0.10 m of where they stand."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 8.0, 0.25)
    n = 300
    p0 = np.stack([rng.uniform(-3, 3, n), rng.uniform(0.1, 3.6, n)], axis=1)
    xy = np.repeat(p0, t.shape[0], axis=0) + rng.normal(0.0, 0.05, (n * t.shape[0], 2))
    tab = table_from_arrays(np.tile(t, n), np.repeat(np.arange(n), t.shape[0]), xy[:, 0], xy[:, 1])
    err = np.hypot(*(BankPredictor(1.0, members).predict_table(tab) - np.repeat(p0, t.shape[0], axis=0)).T)
    return float(np.mean(err[np.tile(t, n) >= 1.0] <= 0.10))


def calibrate_spread(tables: Mapping[str, TrackTable], members: list[IMMSettings], coverage: float = 0.95) -> float:
    """spread_scale that puts ``coverage`` of the pooled errors within 2.45 sigma_m."""
    ratios = []
    pr = BankPredictor(1.0, members, spread_scale=1.0)
    for tab in tables.values():
        t1, _ = targets_of(tab, label="auto")
        xy, sg = pr.table_spread(tab)
        lab = np.isfinite(t1).all(axis=1)
        ratios.append(np.hypot(*(xy[lab] - t1[lab]).T) / (SIGMA_95 * sg[lab]))
    return float(np.quantile(np.concatenate(ratios), coverage))


LEVELS = (("clean", 0.02), ("noise 0.05 m", 0.05), ("noise 0.10 m", 0.1), ("noise 0.15 m", 0.15))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--seed", type=int, default=3)
    args = ap.parse_args(argv)
    tables = tuning_tables(args.seed)
    kf, kr = tune_kalman(tables)
    print(f"kalman: {kf} mean RMSE {kr:.4f} m", flush=True)
    s0, r0 = tune_imm(tables, IMMSettings(), 1)
    print(f"one imm: mean RMSE {r0:.4f} m", flush=True)
    members = [tune_imm({c: tables[c]}, replace(s0, meas_std=lv), 2)[0] for c, lv in LEVELS]
    members.append(replace(members[-1], meas_std=0.3, accel_std=0.2))
    members, rb = tune_bank(tables, members)
    print(f"bank: mean RMSE {rb:.4f} m", flush=True)
    while standing_ok(members) < 0.98:
        members = [replace(m, rate_start=m.rate_start * 0.5) for m in members]
    print(f"bank after the standing rule: mean RMSE {bank_rmse(members, tables):.4f} m", flush=True)
    scale = calibrate_spread(tables, members)
    out = {
        "kalman": kf,
        "imm_members": [{k: round(getattr(m, k), 4) for k in IMM_FIELDS} for m in members],
        "imm_spread_scale": round(scale, 3),
    }
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
