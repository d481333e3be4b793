"""Motion statistics of real and simulated walkers, like with like:
``python -m pipeline.sim.motion_stats [--seeds N] [--seconds S]``.

Both sides are reduced to the same thing: positions at the sensor's 4 Hz inside its field of
view (x -3..3 m, y 0.1..3.6 m), one contiguous piece per person per visit. Real: every UCY
recording of ``datasets/ucy/`` cut into field-of-view windows (`real_pieces`: window centres
on a 2 m grid over the recorded area, rotations 0 and 90 degrees, the whole recording).
Simulated: the walker paths of the bundled scenes (no frames rendered), sampled at 4 Hz and
clipped to the same field of view.

Per piece, with dt = 0.25 s and finite-difference velocities v_k = (p_k+1 - p_k) / dt:

- speed |v_k| (m/s): p10 / p50 / p90 and the share of samples below 0.2 m/s (stopped);
- heading change per 0.25 s |angle(v_k) - angle(v_k-1)| where both speeds exceed 0.3 m/s (deg);
- acceleration |v_k - v_k-1| / dt (m/s^2);
- stop durations: runs of consecutive speeds below 0.2 m/s of at least 0.5 s (s);
- constant-velocity forecast at +1 s from the finite-difference velocity of the last step,
  (p_k - p_k-1) / dt (the same on both sides; no filter): error |p_k + 1 s v - p_k+4| (m),
  median, and hit rate (error <= 0.30 m).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from pipeline.sim.realmotion import FOV_CENTRE, Track, clip_to_fov, cut_window, load_ucy, resample

REPO = Path(__file__).resolve().parents[2]
UCY_DIR = REPO / "datasets" / "ucy"
DT = 0.25
STOP_MPS = 0.2
MOVING_MPS = 0.3
HIT_M = 0.30

F64 = NDArray[np.float64]


def real_pieces(path: str | Path, grid_m: float = 2.0, rotations: tuple[float, ...] = (0.0, 90.0)) -> list[Track]:
    """Field-of-view pieces of a UCY recording at 4 Hz (see the module docstring)."""
    tracks = load_ucy(path)
    allxy = np.concatenate([t.xy for t in tracks])
    t_end = max(float(t.t[-1]) for t in tracks) + 1.0
    lo, hi = allxy.min(axis=0), allxy.max(axis=0)
    out: list[Track] = []
    for rot in rotations:
        for cx in np.arange(lo[0], hi[0] + 1e-9, grid_m):
            for cy in np.arange(lo[1], hi[1] + 1e-9, grid_m):
                out.extend(cut_window(tracks, 0.0, t_end, (float(cx), float(cy)), rotate_deg=rot, to=FOV_CENTRE))
    return out


def sim_pieces(paths_xy: list[tuple[F64, F64]], rate_hz: float = 4.0) -> list[Track]:
    """Field-of-view pieces of simulated paths given as (t (n,), xy (n, 2)) keyframes."""
    return clip_to_fov(resample([Track(i + 1, t, xy) for i, (t, xy) in enumerate(paths_xy)], rate_hz, 0.0))


def _runs(mask: NDArray[np.bool_]) -> list[int]:
    d = np.diff(np.concatenate(([0], mask.astype(np.int8), [0])))
    return [int(e - s) for s, e in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=True)]


def motion_stats(pieces: list[Track]) -> dict[str, float]:
    """The statistics of the module docstring over all pieces (4 Hz, contiguous)."""
    sp: list[F64] = []
    dh: list[F64] = []
    acc: list[F64] = []
    stops: list[float] = []
    err: list[F64] = []
    for tr in pieces:
        p = tr.xy
        if p.shape[0] < 2:
            continue
        v = np.diff(p, axis=0) / DT
        s = np.hypot(v[:, 0], v[:, 1])
        sp.append(s)
        if v.shape[0] >= 2:
            ang = np.arctan2(v[:, 1], v[:, 0])
            d = np.abs((np.diff(ang) + math.pi) % (2 * math.pi) - math.pi)
            mv = (s[1:] > MOVING_MPS) & (s[:-1] > MOVING_MPS)
            dh.append(np.degrees(d[mv]))
            acc.append(np.hypot(*np.diff(v, axis=0).T) / DT)
        stops.extend(r * DT for r in _runs(s < STOP_MPS) if r * DT >= 0.5 - 1e-9)
        if p.shape[0] >= 6:
            k = np.arange(1, p.shape[0] - 4)
            fc = p[k] + (p[k] - p[k - 1]) / DT * 1.0
            err.append(np.hypot(*(fc - p[k + 4]).T))
    S = np.concatenate(sp) if sp else np.zeros(0)
    H = np.concatenate(dh) if dh else np.zeros(0)
    A = np.concatenate(acc) if acc else np.zeros(0)
    E = np.concatenate(err) if err else np.zeros(0)

    def q(a: F64, pc: float) -> float:
        return float(np.percentile(a, pc)) if a.size else float("nan")

    return {
        "pieces": float(len(pieces)),
        "samples": float(S.size),
        "speed_p10": q(S, 10),
        "speed_p50": q(S, 50),
        "speed_p90": q(S, 90),
        "stopped_share": float(np.mean(S < STOP_MPS)) if S.size else float("nan"),
        "heading_p50_deg": q(H, 50),
        "heading_p90_deg": q(H, 90),
        "accel_p50": q(A, 50),
        "accel_p90": q(A, 90),
        "accel_p99": q(A, 99),
        "stops": float(len(stops)),
        "stop_p50_s": float(np.median(stops)) if stops else float("nan"),
        "stop_p90_s": float(np.percentile(stops, 90)) if stops else float("nan"),
        "cv1s_err_p50": q(E, 50),
        "cv1s_hit": float(np.mean(E <= HIT_M)) if E.size else float("nan"),
        "cv1s_rows": float(E.size),
    }


REAL_FILES: tuple[str, ...] = ("crowds_zara03.txt", "students001.txt")
SIM_SCENES: tuple[str, ...] = ("lab", "corridor", "stop_and_go", "crowd")


def scene_pieces(scene_name: str, seeds: list[int], seconds: float) -> list[Track]:
    """Field-of-view pieces of a bundled scene's walker paths over several seeds."""
    from pipeline.sim.scenes import build_paths, load_scene

    sc = load_scene(scene_name)
    out: list[Track] = []
    for seed in seeds:
        paths = build_paths(sc, seconds, np.random.default_rng(seed))
        out.extend(sim_pieces([(p.t, p.xy) for p in paths]))
    return out


ROWS: tuple[tuple[str, str, float], ...] = (
    ("speed_p10", "speed p10 (m/s)", 1.0),
    ("speed_p50", "speed p50 (m/s)", 1.0),
    ("speed_p90", "speed p90 (m/s)", 1.0),
    ("stopped_share", "stopped (< 0.2 m/s) %", 100.0),
    ("heading_p50_deg", "heading change / 0.25 s p50 (deg)", 1.0),
    ("heading_p90_deg", "heading change / 0.25 s p90 (deg)", 1.0),
    ("accel_p50", "acceleration p50 (m/s^2)", 1.0),
    ("accel_p90", "acceleration p90 (m/s^2)", 1.0),
    ("accel_p99", "acceleration p99 (m/s^2)", 1.0),
    ("stops", "stops >= 0.5 s", 1.0),
    ("stop_p50_s", "stop duration p50 (s)", 1.0),
    ("stop_p90_s", "stop duration p90 (s)", 1.0),
    ("cv1s_err_p50", "CV +1 s error p50 (m)", 1.0),
    ("cv1s_hit", "CV +1 s hit rate (<= 0.30 m) %", 100.0),
    ("cv1s_rows", "forecast rows", 1.0),
)


def table(seeds: list[int], seconds: float) -> tuple[list[str], list[dict[str, float]]]:
    """Column names and statistics: real files, then the simulated scenes, then all realistic
    simulated scenes pooled (lab, corridor, stop_and_go)."""
    names: list[str] = []
    cols: list[dict[str, float]] = []
    for f in REAL_FILES:
        names.append(f"real {Path(f).stem}")
        cols.append(motion_stats(real_pieces(UCY_DIR / f)))
    pooled: list[Track] = []
    for sc in SIM_SCENES:
        pcs = scene_pieces(sc, seeds, seconds)
        if sc != "crowd":
            pooled.extend(pcs)
        names.append(f"sim {sc}")
        cols.append(motion_stats(pcs))
    names.append("sim lab+corridor+stop_and_go")
    cols.append(motion_stats(pooled))
    return names, cols


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pipeline.sim.motion_stats", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=4, help="simulated seeds per scene (1..N)")
    ap.add_argument("--seconds", type=float, default=120.0, help="simulated seconds per seed")
    args = ap.parse_args(argv)
    names, cols = table(list(range(1, args.seeds + 1)), args.seconds)
    print("| statistic | " + " | ".join(names) + " |")
    print("|---|" + "---|" * len(names))
    for key, label, scale in ROWS:
        cells = []
        for c in cols:
            v = c[key] * scale
            cells.append(f"{v:.0f}" if key in ("stops", "cv1s_rows") else f"{v:.2f}" if abs(v) < 10 else f"{v:.1f}")
        print(f"| {label} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
