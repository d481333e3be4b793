"""The tracker on real pedestrian motion: ``python -m pipeline.track.realmotion``.

Cuts windows of the real UCY recordings (``datasets/ucy/*.txt``: ``frame id x y``, 2.5 Hz,
metres) into the sensor's field of view and replays a tracker over oracle detections of them
(`pipeline.track.oracle.replay`: true position + Gaussian centroid noise, no detector). A window
is a time span, a rotation about a centre point of the recording and the shift that puts that
point at the middle of the field of view; every person's track is interpolated linearly to the
frame times (no extrapolation: people enter and leave as they did), and rows outside the field
of view are dropped. Windows are drawn at random (seeded) until they hold ``min_people`` ..
``max_people`` people in view at once on average and never more than ``max_people``.

This is what the simulator cannot tell: how the tracker does on the way real people accelerate,
turn, stop and pass each other. It has no echo model (no missed or merged detections unless
``--merge-m``); for the full pipeline on real motion render the windows (``--write DIR`` writes
each as ``t,id,x,y`` CSV for ``simulate-session --trajectories``) and run ``track`` +
``evaluate-tracking`` on them.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pipeline.track.params import TrackerParams

UCY_DIR = Path(__file__).resolve().parents[2] / "datasets" / "ucy"
UCY_FPS = 25.0  # the recordings' frame numbers count video frames at 25 Hz (annotated every 10)
Fov = tuple[float, float, float, float]
FOV: Fov = (-3.0, 3.0, 0.1, 3.6)


def load_ucy(path: str | Path) -> pd.DataFrame:
    """A UCY split file (whitespace-separated ``frame id x y``) as columns t (s), id, x, y (m),
    sorted by id and t. Raises ValueError naming the file and line of a malformed row."""
    rows: list[tuple[float, int, float, float]] = []
    with Path(path).open(encoding="utf-8") as fh:
        for n, line in enumerate(fh, 1):
            parts = line.split()
            if not parts:
                continue
            if len(parts) != 4:
                raise ValueError(f"{path}: line {n}: expected 4 fields 'frame id x y', got {len(parts)}")
            try:
                f, i, x, y = (float(p) for p in parts)
            except ValueError:
                raise ValueError(f"{path}: line {n}: not numbers: {line.strip()!r}") from None
            rows.append((f / UCY_FPS, int(i), x, y))
    if not rows:
        raise ValueError(f"{path}: no rows (expected 'frame id x y' lines)")
    df = pd.DataFrame(rows, columns=["t", "id", "x", "y"])
    return df.sort_values(["id", "t"], kind="stable").reset_index(drop=True)


@dataclass(frozen=True)
class Window:
    """A cut of a recording: start time ``t0`` (s, recording clock), ``seconds`` long, rotated
    by ``angle_rad`` about ``centre`` (m, recording frame), which lands on the middle of the
    field of view; ``mirror`` reflects x first (x -> -x about the centre)."""

    t0: float
    seconds: float
    centre: tuple[float, float]
    angle_rad: float
    mirror: bool = False


def cut(
    rec: pd.DataFrame, w: Window, rate_hz: float = 4.0, fov: Fov = FOV
) -> pd.DataFrame:
    """The window as ground truth: columns frame, t (s from 0), id, x, y (m, sensor frame),
    visible (1); one row per person in view and frame, frames at ``rate_hz``. Person ids are
    renumbered 1.. in order of appearance."""
    times = np.arange(0.0, w.seconds - 1e-9, 1.0 / rate_hz)
    c, s = np.cos(w.angle_rad), np.sin(w.angle_rad)
    mid = ((fov[0] + fov[1]) / 2.0, (fov[2] + fov[3]) / 2.0)
    out: list[pd.DataFrame] = []
    for _pid, g in rec[(rec["t"] <= w.t0 + w.seconds + 1.0) & (rec["t"] >= w.t0 - 1.0)].groupby("id"):
        tt = g["t"].to_numpy() - w.t0
        if len(tt) < 2:
            continue
        k = (times >= tt[0]) & (times <= tt[-1])
        if not k.any():
            continue
        ft = times[k]
        dx = np.interp(ft, tt, g["x"].to_numpy()) - w.centre[0]
        dy = np.interp(ft, tt, g["y"].to_numpy()) - w.centre[1]
        if w.mirror:
            dx = -dx
        x = c * dx - s * dy + mid[0]
        y = s * dx + c * dy + mid[1]
        inside = (x >= fov[0]) & (x <= fov[1]) & (y >= fov[2]) & (y <= fov[3])
        if not inside.any():
            continue
        frames = np.flatnonzero(k)[inside]
        out.append(pd.DataFrame({"frame": frames, "t": ft[inside], "x": x[inside], "y": y[inside]})
                   .assign(first=frames[0], src=_pid))
    if not out:
        return pd.DataFrame(columns=["frame", "t", "id", "x", "y", "visible"])
    df = pd.concat(out, ignore_index=True)
    order = df.groupby("src")["first"].first().sort_values(kind="stable")
    ids = {src: i + 1 for i, src in enumerate(order.index)}
    df["id"] = df["src"].map(ids).astype(int)
    df["visible"] = 1
    return df[["frame", "t", "id", "x", "y", "visible"]].sort_values(["frame", "id"]).reset_index(drop=True)


def occupancy(gt: pd.DataFrame, n_frames: int) -> tuple[float, int]:
    """(mean, max) number of people in view per frame over ``n_frames`` frames."""
    counts = np.bincount(gt["frame"].to_numpy(dtype=np.int64), minlength=n_frames)[:n_frames]
    return float(counts.mean()), int(counts.max()) if counts.size else 0


def draw_windows(
    rec: pd.DataFrame,
    n: int,
    seconds: float,
    rng: np.random.Generator,
    min_people: float = 2.0,
    max_people: int = 6,
    rate_hz: float = 4.0,
    max_tries: int = 20000,
) -> list[tuple[Window, pd.DataFrame]]:
    """``n`` random windows of ``seconds`` s whose mean occupancy is >= ``min_people`` and whose
    peak is <= ``max_people`` (centre uniform over the recording's area, any rotation, mirrored
    half the time). Raises RuntimeError when ``max_tries`` draws do not give ``n``."""
    t_lo, t_hi = float(rec["t"].min()), float(rec["t"].max()) - seconds
    if t_hi <= t_lo:
        raise ValueError(f"the recording ({t_hi - t_lo + seconds:.0f} s) is shorter than {seconds} s")
    x_lo, x_hi = np.quantile(rec["x"], [0.05, 0.95])
    y_lo, y_hi = np.quantile(rec["y"], [0.05, 0.95])
    n_frames = int(round(seconds * rate_hz))
    got: list[tuple[Window, pd.DataFrame]] = []
    for _ in range(max_tries):
        w = Window(
            t0=float(rng.uniform(t_lo, t_hi)),
            seconds=seconds,
            centre=(float(rng.uniform(x_lo, x_hi)), float(rng.uniform(y_lo, y_hi))),
            angle_rad=float(rng.uniform(-np.pi, np.pi)),
            mirror=bool(rng.random() < 0.5),
        )
        gt = cut(rec, w, rate_hz)
        if gt.empty:
            continue
        mean, peak = occupancy(gt, n_frames)
        if mean >= min_people and peak <= max_people:
            got.append((w, gt))
            if len(got) == n:
                return got
    raise RuntimeError(f"only {len(got)} of {n} windows with {min_people}-{max_people} people in {max_tries} draws")


def real_motion_windows(
    n_per_file: int = 10, seconds: float = 60.0, seed: int = 0, files: Sequence[str | Path] | None = None
) -> list[tuple[str, Window, pd.DataFrame]]:
    """``n_per_file`` windows of each recording (default: both UCY files), seeded:
    (name ``<file stem>_<k>``, window, ground truth)."""
    rng = np.random.default_rng(seed)
    paths = [Path(f) for f in files] if files else sorted(UCY_DIR.glob("*.txt"))
    if not paths:
        raise FileNotFoundError(f"no recordings in {UCY_DIR}")
    out: list[tuple[str, Window, pd.DataFrame]] = []
    for p in paths:
        rec = load_ucy(p)
        for k, (w, gt) in enumerate(draw_windows(rec, n_per_file, seconds, rng)):
            out.append((f"{p.stem}_{k}", w, gt))
    return out


def score_windows(
    windows: Sequence[tuple[str, Window, pd.DataFrame]],
    params: TrackerParams,
    sigma: float,
    merge_m: float = 0.0,
    seed: int = 0,
) -> list[dict[str, Any]]:
    """Oracle replay (`pipeline.track.oracle.replay`) + `evaluate` (0.5 m, field of view) of
    every window: one dict per window (``window``, ``sigma_m`` and the `TrackingScores`)."""
    from pipeline.metrics.tracking import evaluate
    from pipeline.track.oracle import replay

    rows = []
    for k, (name, _w, gt) in enumerate(windows):
        trk = replay(gt, params, sigma, merge_m, seed + k, fov=FOV)
        sc = evaluate(trk, gt, 0.5, FOV).as_dict()
        rows.append({"window": name, "sigma_m": sigma, "merge_m": merge_m, **sc})
    return rows


def write_trajectories(gt: pd.DataFrame, path: str | Path) -> None:
    """A window as ``t,id,x,y`` CSV (seconds, sensor metres), the input of
    ``simulate-session --trajectories``."""
    gt[["t", "id", "x", "y"]].to_csv(path, index=False, float_format="%.4f")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m pipeline.track.realmotion", description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--params", default=None, help="params file or bundled profile name (its tracker block)")
    ap.add_argument("--tracker", choices=("nearest", "kalman"), default=None)
    ap.add_argument("--windows", type=int, default=10, help="windows per recording")
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--sigma", type=float, nargs="+", default=[0.0, 0.09], help="centroid noise (m per axis)")
    ap.add_argument("--merge-m", type=float, default=0.0, help="merge walkers closer than this (m)")
    ap.add_argument("--seed", type=int, default=0, help="seeds the windows and the noise")
    ap.add_argument("--write", type=Path, default=None, help="write each window as DIR/<name>.csv (t,id,x,y)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    from pipeline.cli import exit_code_of

    return exit_code_of(lambda: _run(args))


def _run(args: argparse.Namespace) -> int:
    from pipeline.track.cli import load_params

    params = load_params(args.params, args.tracker).tracker
    wins = real_motion_windows(args.windows, args.seconds, args.seed)
    if args.write is not None:
        args.write.mkdir(parents=True, exist_ok=True)
        for name, _w, gt in wins:
            write_trajectories(gt, args.write / f"{name}.csv")
    rows = [r for sg in args.sigma for r in score_windows(wins, params, sg, args.merge_m, args.seed)]
    if args.json:
        print(json.dumps(rows, indent=1))
        return 0
    print(f"tracker {params.kind}, {len(wins)} windows of {args.seconds:.0f} s, seed {args.seed}")
    print(f"{'window':22s} {'sigma':>6s} {'MOTA':>6s} {'IDF1':>6s} {'IDsw':>5s} {'noise':>6s}")
    for r in rows:
        print(f"{r['window']:22s} {r['sigma_m']:6.3f} {r['mota']:6.3f} {r['idf1']:6.3f} "
              f"{r['id_switches']:5d} {r['noise_id_share']:6.3f}")
    for sg in args.sigma:
        sel = [r for r in rows if r["sigma_m"] == sg]
        print(f"{'mean':22s} {sg:6.3f} {np.mean([r['mota'] for r in sel]):6.3f} "
              f"{np.mean([r['idf1'] for r in sel]):6.3f} {sum(r['id_switches'] for r in sel):5d} "
              f"{np.mean([r['noise_id_share'] for r in sel]):6.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
