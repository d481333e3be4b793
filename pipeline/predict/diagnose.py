"""Where the +1 s error on pipeline tracks comes from: ``python -m pipeline.predict.diagnose``.

For pipeline ``tracks.csv`` files with their sessions' ``ground_truth.csv``, every confirmed
row matched to a visible pedestrian (nearest within 0.5 m, as ``label-tracks``) with a true
position 1 s later is scored with the predictors given plus four reference forecasts:

- ``zero``: the track's current position (no motion);
- ``pos+true_disp``: the track's current position + the pedestrian's true 1 s displacement, so
  its error is exactly the current-position error (centroid noise / bias): no predictor that
  starts from the track's position without correcting it can do better;
- ``pos+true_v``: the track's current position + the pedestrian's true velocity x 1 s: constant
  velocity with a perfect velocity estimate (the ceiling of any cv-type forecast on the scene's
  choreography of turns, stops and restarts);
- ``pos+track_v``: = ``cv``.

Splits: stationary (true 1 s displacement < 0.2 m) vs moving; whether the same track 1 s later
is matched to the same pedestrian (``same``), to another one (``switch``: the track jumps
to a neighbour), or has no confirmed row then (``ends``).
"""

from __future__ import annotations

import argparse
import csv
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pipeline.metrics.prediction import summarize
from pipeline.predict.api import predict_table
from pipeline.predict.dataset import (
    DEFAULT_TOL_S,
    _gt_at,
    _read_ground_truth,
    match_rows_to_ground_truth,
    table_from_arrays,
)
from pipeline.predict.types import Predictor

STATIONARY_M = 0.2


def _true_velocity(path: str | Path) -> dict[tuple[int, int], tuple[float, float]]:
    with open(path, newline="", encoding="utf-8") as fh:
        return {
            (int(r["frame"]), int(r["id"])): (float(r["vx"]), float(r["vy"]))
            for r in csv.DictReader(fh)
        }


def session_rows(tracks_csv: str | Path, gt_csv: str | Path, prefix: str = "") -> dict[str, Any]:
    """Arrays of one session's confirmed rows: t, id, x, y, vx, vy (tracker), frame, gid (matched
    pedestrian or -1), true (x, y) now, true (x, y) at +1 s (NaN when none), true velocity now,
    and ``later``: 1 same pedestrian 1 s later, 0 another, -1 no confirmed row then."""
    with open(tracks_csv, newline="", encoding="utf-8") as fh:
        rows = [r for r in csv.DictReader(fh) if r.get("status", "confirmed").strip() == "confirmed"]
    gt = _read_ground_truth(gt_csv)
    gv = _true_velocity(gt_csv)
    match = match_rows_to_ground_truth(rows, gt)
    n = len(rows)
    t = np.array([float(r["t"]) for r in rows])
    fr = np.array([int(float(r["frame"])) for r in rows])
    now = np.full((n, 2), np.nan)
    fut = np.full((n, 2), np.nan)
    vel = np.full((n, 2), np.nan)
    for i, g in enumerate(match):
        if g is None:
            continue
        p = _gt_at(gt, g, float(t[i]), DEFAULT_TOL_S)
        q = _gt_at(gt, g, float(t[i]) + 1.0, DEFAULT_TOL_S)
        if p is not None:
            now[i] = p
        if q is not None:
            fut[i] = q
        vel[i] = gv.get((int(fr[i]), g), (np.nan, np.nan))
    later = np.full(n, -1)
    by_track: dict[str, list[int]] = {}
    for i, r in enumerate(rows):
        by_track.setdefault(r["id"], []).append(i)
    for idx in by_track.values():
        ts = t[idx]
        for a, i in enumerate(idx):
            j = int(np.searchsorted(ts, ts[a] + 1.0))
            for c in (j - 1, j):
                if 0 <= c < len(idx) and abs(ts[c] - ts[a] - 1.0) <= DEFAULT_TOL_S:
                    later[i] = int(match[idx[c]] == match[i])
    return {
        "t": t,
        "id": [prefix + r["id"] for r in rows],
        "x": np.array([float(r["x"]) for r in rows]),
        "y": np.array([float(r["y"]) for r in rows]),
        "vx": np.array([float(r["vx"]) for r in rows]),
        "vy": np.array([float(r["vy"]) for r in rows]),
        "gid": np.array([-1 if g is None else g for g in match]),
        "true_now": now,
        "true_1s": fut,
        "true_v": vel,
        "later": later,
    }


def diagnose(
    sessions: Sequence[tuple[str | Path, str | Path]],
    predictors: Mapping[str, Predictor],
) -> dict[str, Any]:
    """Error decomposition over the labelled rows of all sessions (see the module docstring)."""
    parts = [session_rows(tr, gt, prefix=f"s{k}-") for k, (tr, gt) in enumerate(sessions)]
    ids: list[str] = sum((p["id"] for p in parts), [])
    cat: dict[str, NDArray[Any]] = {
        k: np.concatenate([p[k] for p in parts]) for k in parts[0] if k != "id"
    }
    table = table_from_arrays(cat["t"], ids, cat["x"], cat["y"], cat["vx"], cat["vy"])
    order = table.row  # sorted row k is input row order[k]
    pos = np.stack([cat["x"], cat["y"]], 1)
    fut = cat["true_1s"]
    lab = np.isfinite(fut).all(1) & np.isfinite(cat["true_now"]).all(1)
    forecasts: dict[str, NDArray[np.float64]] = {
        "zero": pos,
        "pos+true_disp": pos + (fut - cat["true_now"]),
        "pos+true_v": pos + np.nan_to_num(cat["true_v"]),
        "pos+track_v": pos + np.stack([cat["vx"], cat["vy"]], 1),
    }
    for name, pr in predictors.items():
        p_sorted = predict_table(pr, table)
        p = np.empty_like(p_sorted)
        p[order] = p_sorted
        forecasts[name] = p
    disp = np.hypot(*(fut - cat["true_now"]).T)
    splits = {
        "all": lab,
        "stationary": lab & (disp < STATIONARY_M),
        "moving": lab & (disp >= STATIONARY_M),
        "same": lab & (cat["later"] == 1),
        "switch": lab & (cat["later"] == 0),
        "ends": lab & (cat["later"] == -1),
    }
    cur = np.hypot(*(pos - cat["true_now"]).T)[lab]
    out: dict[str, Any] = {
        "rows": int(len(cat["t"])),
        "labelled": int(lab.sum()),
        "current_position_error": {
            "rms_m": float(np.sqrt(np.mean(cur**2))),
            "median_m": float(np.median(cur)),
            "share_le_0.30": float(np.mean(cur <= 0.30)),
            "mean_offset_m": [float(v) for v in (pos - cat["true_now"])[lab].mean(0)],
        },
        "splits": {},
    }
    for sname, m in splits.items():
        out["splits"][sname] = {"n": int(m.sum())}
        for fname, f in forecasts.items():
            e = np.hypot(*(f[m] - fut[m]).T)
            out["splits"][sname][fname] = summarize(e)
    return out


def format_report(rep: Mapping[str, Any]) -> str:
    c = rep["current_position_error"]
    lines = [
        f"{rep['labelled']} labelled rows of {rep['rows']} confirmed; current-position error "
        f"rms {c['rms_m']:.3f} m, median {c['median_m']:.3f} m, {100 * c['share_le_0.30']:.1f} % <= 0.30 m",
    ]
    for sname, d in rep["splits"].items():
        lines.append(f"[{sname}] n={d['n']}")
        for fname, r in d.items():
            if fname == "n" or not r["n"]:
                continue
            lines.append(
                f"  {fname:<16}rmse {r['rmse_m']:.3f}  hit {100 * r['hit_rate']:5.1f} %  median {r['median_m']:.3f}"
            )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pipeline.predict.diagnose", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("pairs", nargs="*", help="TRACKS.csv GROUND_TRUTH.csv [TRACKS.csv GROUND_TRUTH.csv ...]")
    ap.add_argument("--model", action="append", default=[],
                    help="predictor to include (lstm | cv | kalman | checkpoint path); repeatable")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--sim-ceiling", action="store_true",
                    help="instead: classify the rows of simulated validation (30 min, seed 2)")
    args = ap.parse_args(argv)
    if args.sim_ceiling:
        print(json.dumps(simulated_ceiling(), indent=1))
        return 0
    if len(args.pairs) % 2:
        ap.error("give TRACKS.csv GROUND_TRUTH.csv pairs")
    from pipeline.predict.api import predictor_from_name

    preds = {Path(m).stem if m.endswith(".pt") else m: predictor_from_name(m) for m in args.model}
    rep = diagnose(list(zip(args.pairs[::2], args.pairs[1::2], strict=True)), preds)
    print(json.dumps(rep, indent=1) if args.json else format_report(rep))
    return 0




def simulated_ceiling(minutes: float = 30.0, seed: int = 2) -> dict[str, Any]:
    """Why constant velocity is (nearly) the best hit rate on simulated validation.

    Re-runs the trajectory simulator exactly as ``simulate-trajectories --minutes M --seed S``
    and classifies every labelled row by what happens in its next second: ``pause_onset`` (the
    walker stops), ``restart`` (a pause ends), ``turn`` (a heading change > 12 deg between
    steps, i.e. a sharp turn), ``paused``, ``walk``. Pauses and turns are drawn per step with
    fixed probabilities (memoryless), so nothing in the history announces them; the cv forecast
    (the simulator's own velocity) is the most likely future of every row.

    ``shortened``: the cv forecast moved back along the heading by d metres (d = 0 .. 0.30 m),
    the best a point forecast can do for hits by hedging towards a stop: for each d its hit rate
    and RMSE, so the hit-rate / RMSE trade-off of hedging is on record.
    """
    from pipeline.sim.trajectories import TrajectoryParams, simulate

    prm = TrajectoryParams()
    k1 = int(round(prm.rate_hz))
    trajs = simulate(prm, minutes * 60.0, np.random.default_rng(seed))
    kinds: list[str] = []
    now: list[NDArray[np.float64]] = []
    disp: list[NDArray[np.float64]] = []
    fut: list[NDArray[np.float64]] = []
    thr = np.radians(12.0)
    for tr in trajs:
        v, p = tr.v, tr.paused
        hd = np.arctan2(v[:, 1], v[:, 0])
        for i in range(len(tr.xy) - k1):
            now.append(tr.xy[i])
            disp.append(v[i] * k1 * prm.dt)
            fut.append(tr.xy[i + k1])
            if p[i] and not p[i + 1 : i + k1].all():
                kind = "restart"
            elif not p[i] and p[i + 1 : i + k1].any():
                kind = "pause_onset"
            elif p[i]:
                kind = "paused"
            else:
                dh = np.abs((np.diff(hd[i : i + k1]) + np.pi) % (2 * np.pi) - np.pi)
                kind = "turn" if dh.max() > thr else "walk"
            kinds.append(kind)
    xy0, dv, xy1 = np.array(now).reshape(-1, 2), np.array(disp).reshape(-1, 2), np.array(fut).reshape(-1, 2)
    err = np.hypot(*(xy0 + dv - xy1).T)  # the cv forecast's error of every row
    kk = np.array(kinds)
    out: dict[str, Any] = {"minutes": minutes, "seed": seed, "cv": summarize(err), "by_kind": {}}
    for k in ("walk", "paused", "turn", "pause_onset", "restart"):
        m = kk == k
        out["by_kind"][k] = {"n": int(m.sum()), "cv_misses": int(np.sum(err[m] > 0.30))}
    n = err.shape[0]
    ev = sum(out["by_kind"][k]["cv_misses"] for k in ("pause_onset", "restart"))
    out["hit_rate_if_every_turn_and_walk_row_hit"] = 1.0 - ev / n
    length = np.hypot(dv[:, 0], dv[:, 1])
    unit = dv / np.maximum(length, 1e-12)[:, None]
    out["shortened"] = []
    for d in np.arange(0.0, 0.301, 0.03):
        fc = xy0 + np.maximum(length - d, 0.0)[:, None] * unit
        s = summarize(np.hypot(*(fc - xy1).T))
        out["shortened"].append({"d_m": round(float(d), 2), "hit_rate": s["hit_rate"], "rmse_m": s["rmse_m"]})
    return out


if __name__ == "__main__":
    raise SystemExit(main())
