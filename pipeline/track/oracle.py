"""Tracker ceiling on ground-truth detections: ``python -m pipeline.track.oracle SESSION...``.

Replays a tracker over detections made from a rendered session's ground truth instead of its
frames: every *visible* pedestrian of a frame becomes one detection at its true position plus
Gaussian noise of ``sigma`` metres per axis, and pedestrians closer than ``merge_m`` to each
other are merged into one detection at their mean (the detector's merged blobs). The tracks are
scored exactly like ``evaluate-tracking`` (radius 0.5 m, field-of-view clip, invisible
pedestrians don't-care). With ``sigma = 0`` and no merging this is the best the tracker can do
on the scene's motion alone; raising ``sigma`` to the detector's centroid error (about 0.09 m
RMS) and merging at 0.5 m shows how much of a tracking score is lost to the detector. With
``--detections-root`` only the walkers the real detector found are kept (a detection of that
frame in the run's ``detections.csv`` within 0.3 m): the real detector's misses with exact
association otherwise, which separates "missed" from "mis-placed".

No protection feedback (there are no frames) and no echo liveness: use this to compare
trackers and their parameters, not as a substitute for ``track`` + ``evaluate-tracking``. The
tracker sees the frames that have ground-truth rows (a rendered session has a row per
pedestrian and frame; a frame with nobody in the scene at all would be skipped).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from pipeline.detect.types import Detection, MetreBox
from pipeline.metrics.tracking import evaluate, load_ground_truth, session_fov
from pipeline.track.params import TrackerParams
from pipeline.track.step import Tracker

F64 = NDArray[np.float64]


def oracle_detections(xy: F64, sigma: float, merge_m: float, rng: np.random.Generator) -> list[Detection]:
    """Detections for one frame from the true positions ``xy`` (N, 2) m of its visible walkers.

    Noise N(0, ``sigma``) m is added per axis (one draw per walker, in row order); walkers
    linked by chains of distances below ``merge_m`` (m, true positions) give one detection at
    the mean of their noisy positions. Each detection is a 0.5 m square of 2000 pixels.
    """
    n = xy.shape[0]
    noisy = xy + rng.normal(0.0, sigma, size=(n, 2)) if sigma > 0.0 else xy.astype(np.float64)
    group = np.arange(n)
    if merge_m > 0.0 and n > 1:
        d = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1])
        for i in range(n):  # union by relabelling (n is a handful of walkers)
            for j in range(i + 1, n):
                if d[i, j] < merge_m and group[i] != group[j]:
                    group[group == group[j]] = group[i]
    out: list[Detection] = []
    for g in sorted(set(group.tolist()), key=lambda g: int(np.flatnonzero(group == g)[0])):
        x, y = noisy[group == g].mean(axis=0).tolist()
        out.append(
            Detection(
                x=x, y=y, n_points=2000, extent_m=0.5, box_m=MetreBox(x - 0.25, y - 0.25, x + 0.25, y + 0.25)
            )
        )
    return out


def replay(
    gt: pd.DataFrame,
    params: TrackerParams,
    sigma: float,
    merge_m: float,
    seed: int,
    found: dict[int, F64] | None = None,
    found_radius_m: float = 0.3,
    fov: tuple[float, float, float, float] | None = None,
) -> pd.DataFrame:
    """Run a tracker over the oracle detections of a ground-truth table (columns frame, t, id,
    x, y, visible; one row per pedestrian and frame). ``found`` (frame -> (K, 2) m positions of
    a real detector's detections), when given, keeps only the visible walkers with one of them
    within ``found_radius_m``. Returns the reported tracks (t, frame, id, x, y) like
    ``tracks.csv``. ``fov``: the field of view the tracker is told (as `Pipeline` tells it the
    sensor's). Seeded: the same inputs give the same tracks."""
    if sigma < 0.0 or merge_m < 0.0:
        raise ValueError(f"sigma ({sigma}) and merge_m ({merge_m}) must be >= 0 m")
    rng = np.random.default_rng(seed)
    tracker = Tracker(params, fov)
    rows: list[dict[str, Any]] = []
    for frame, gf in gt.sort_values(["frame", "id"]).groupby("frame", sort=True):
        t = float(gf["t"].iloc[0])
        xy = gf.loc[gf["visible"] == 1, ["x", "y"]].to_numpy(dtype=np.float64)
        if found is not None:
            q = found.get(int(frame), np.zeros((0, 2)))
            near = np.hypot(xy[:, None, 0] - q[None, :, 0], xy[:, None, 1] - q[None, :, 1])
            xy = xy[(near <= found_radius_m).any(axis=1)] if q.shape[0] else xy[:0]
        dets = oracle_detections(xy, sigma, merge_m, rng)
        out = tracker.update(dets, t)
        rows.extend({"t": t, "frame": int(frame), "id": tr.id, "x": tr.x, "y": tr.y} for tr in out.tracks)
    return pd.DataFrame(rows, columns=["t", "frame", "id", "x", "y"])


def load_found(path: str | Path) -> dict[int, F64]:
    """Detections of a ``detections.csv`` (columns frame, x, y) by frame: (K, 2) m arrays."""
    df = pd.read_csv(path)
    missing = [c for c in ("frame", "x", "y") if c not in df.columns]
    if missing:
        raise ValueError(f"{path}: missing column(s) {', '.join(missing)}")
    return {int(f): g[["x", "y"]].to_numpy(dtype=np.float64) for f, g in df.groupby("frame")}


def oracle_scores(
    sessions: Sequence[str | Path],
    params: TrackerParams,
    sigma: float,
    merge_m: float,
    seed: int = 0,
    detections_root: str | Path | None = None,
) -> list[dict[str, Any]]:
    """`replay` + `evaluate` (radius 0.5 m, field-of-view clip) for every session directory:
    one dict per session (``session``, ``sigma_m``, ``merge_m`` and the `TrackingScores`
    fields). With ``detections_root``, session S keeps only the walkers found in
    ``detections_root/<S's folder name>/detections.csv`` (what ``track S --out`` writes).
    Raises ValueError naming the file for a missing or malformed input."""
    out: list[dict[str, Any]] = []
    for s in sessions:
        gt_csv = Path(s) / "ground_truth.csv"
        if not gt_csv.is_file():
            raise FileNotFoundError(f"{s}: no ground_truth.csv (expected a rendered session directory)")
        gt = load_ground_truth(gt_csv)  # checks every cell it needs (file, line, column)
        found = None
        if detections_root is not None:
            dpath = Path(detections_root) / Path(s).name / "detections.csv"
            if not dpath.is_file():
                raise FileNotFoundError(f"{dpath}: no detections.csv (run `track {s} --out {dpath.parent}`)")
            found = load_found(dpath)
        fov = session_fov(gt_csv)
        trk = replay(gt, params, sigma, merge_m, seed, found, fov=fov)
        sc = evaluate(trk, gt, 0.5, fov).as_dict()
        out.append({"session": str(s), "sigma_m": sigma, "merge_m": merge_m, **sc})
    return out


def main(argv: list[str] | None = None) -> int:
    """Command line: print a per-session table (or ``--json`` rows); exit 2 with a one-line
    error on bad input, like ``python -m pipeline``."""
    ap = argparse.ArgumentParser(
        prog="python -m pipeline.track.oracle", description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("sessions", nargs="+", help="rendered session directories (with ground_truth.csv)")
    ap.add_argument(
        "--params", default=None, help="Params JSON/YAML or bundled profile name (its tracker block is used)"
    )
    ap.add_argument("--tracker", choices=("nearest", "kalman"), default=None, help="override tracker.kind")
    ap.add_argument("--sigma", type=float, nargs="+", default=[0.0, 0.09], help="detection noise (m per axis)")
    ap.add_argument("--merge-m", type=float, default=0.0, help="merge walkers closer than this (m)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--detections-root", type=Path, default=None,
        help="keep only walkers found by a real run: ROOT/<session folder name>/detections.csv",
    )
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    from pipeline.cli import exit_code_of

    return exit_code_of(lambda: _run(args))


def _run(args: argparse.Namespace) -> int:
    from pipeline.track.cli import load_params

    params = load_params(args.params, args.tracker).tracker
    rows = [r for sg in args.sigma for r in oracle_scores(
        args.sessions, params, sg, args.merge_m, args.seed, args.detections_root
    )]
    if args.json:
        print(json.dumps(rows, indent=1))
        return 0
    found = f", walkers found in {args.detections_root}" if args.detections_root else ""
    print(f"tracker {params.kind}, merge < {args.merge_m:.2f} m, seed {args.seed}{found}")
    print(f"{'session':28s} {'sigma':>6s} {'MOTA':>6s} {'IDF1':>6s} {'IDsw':>5s}")
    for r in rows:
        print(f"{Path(r['session']).name:28s} {r['sigma_m']:6.3f} {r['mota']:6.3f} {r['idf1']:6.3f} {r['id_switches']:5d}")
    for sg in args.sigma:
        sel = [r for r in rows if r["sigma_m"] == sg]
        print(
            f"{'mean':28s} {sg:6.3f} {np.mean([r['mota'] for r in sel]):6.3f} "
            f"{np.mean([r['idf1'] for r in sel]):6.3f} {sum(r['id_switches'] for r in sel):5d}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
