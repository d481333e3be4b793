"""Tracking figures for ``python -m pipeline bench``.

- ``track_ms_per_frame_10_tracks``: mean CPU milliseconds (thread time) of one `track_step`
  (default kind) with 10 live tracks, on scripted detections of 10 walkers with centroid jitter;
  ``track_ms_per_frame_10_tracks_by_kind`` gives CPU and wall ms for each kind.
- ``pipeline_fps``: frames per second of detect + track (no prediction) over the first
  ``--frames`` frames of ``sample_sessions/lab``.
- ``tracking_scenes`` (only when the section is asked for explicitly, ``--only tracking``, as it
  runs the whole pipeline twice per scene): MOTA, IDF1, HOTA, ID switches, noise-ID share ... of
  ``nearest`` and ``kalman`` on every ``sample_sessions/*`` session with ground truth, or on
  the ``--sessions`` given; with ``--params P.json`` both trackers run on that file's detection
  (and kalman) settings, ``tracker.kind`` set per column, and
  ``track_ms_per_frame_10_tracks_params`` times that file's tracker.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.config import Params
from pipeline.detect.types import Detection, MetreBox
from pipeline.track.params import TrackerParams
from pipeline.track.step import init_track_state, track_step

SAMPLES = Path(__file__).resolve().parents[2] / "sample_sessions"
SCORE_KEYS = (
    "mota", "idf1", "hota", "motp_m", "id_switches", "fragmentations", "mostly_tracked",
    "mostly_lost", "n_gt_ids", "n_track_ids", "false_tracks", "noise_id_share",
)


def _walker_detections(n_frames: int, n_walkers: int, rng: np.random.Generator) -> list[list[Detection]]:
    """Detections of walkers bouncing inside x in [-2.8, 2.8], y in [1.1, 3.5] at 4 Hz, with
    5 cm centroid jitter, on parallel lanes 0.24 m apart (so 10 tracks stay separate)."""
    pos = np.column_stack([rng.uniform(-2.5, 2.5, n_walkers), np.linspace(1.2, 3.4, n_walkers)])
    vel = np.column_stack([rng.choice([-1.0, 1.0], n_walkers) * rng.uniform(0.6, 1.6, n_walkers),
                           np.zeros(n_walkers)])
    frames: list[list[Detection]] = []
    for _ in range(n_frames):
        pos = pos + vel * 0.25
        out = (pos[:, 0] < -2.8) | (pos[:, 0] > 2.8)
        vel[out, 0] *= -1.0
        z = pos + rng.normal(0.0, 0.05, pos.shape)
        frames.append(
            [Detection(float(x), float(y), 120, 0.3, MetreBox(x - 0.15, y - 0.15, x + 0.15, y + 0.15))
             for x, y in z]
        )
    return frames


def time_tracker(
    params: TrackerParams, n_frames: int = 400, n_walkers: int = 10, seed: int = 7
) -> tuple[float, float]:
    """Mean ms per `track_step` over the frames where ``n_walkers`` tracks are live:
    (thread CPU time, wall time). CPU time is the figure that does not depend on how busy the
    machine is; wall time is what a caller waits on an idle machine-share."""
    frames = _walker_detections(n_frames, n_walkers, np.random.default_rng(seed))
    state = init_track_state(params)
    cpu: list[float] = []
    wall: list[float] = []
    for k, dets in enumerate(frames):
        c0, t0 = time.thread_time(), time.perf_counter()
        state, out = track_step(state, dets, 0.25 * k, params)
        c1, t1 = time.thread_time(), time.perf_counter()
        if len(out.tracks) == n_walkers:
            cpu.append(c1 - c0)
            wall.append(t1 - t0)
    if not cpu:
        raise RuntimeError(f"{params.kind}: never had {n_walkers} live tracks in the bench scene")
    return 1e3 * float(np.mean(cpu)), 1e3 * float(np.mean(wall))


def pipeline_fps(session: Path, frames: int, params: Params | None = None) -> float:
    """Frames per second of detect + track (predictor off) over the first ``frames`` frames."""
    from pipeline.runner import run_session

    p = (params or Params()).model_copy(deep=True)
    p.predictor.kind = "none"
    run = run_session(session, p, limit=frames)
    return run.n_frames / run.wall_s


def score_session(session: Path, kind: str, params: Params | None = None) -> dict[str, Any]:
    """Run the pipeline with tracker ``kind`` (no prediction) on a session with
    ``ground_truth.csv`` and score it; returns the figures of `SCORE_KEYS` plus fps."""
    import pandas as pd

    from pipeline.metrics.tracking import evaluate, load_ground_truth, session_fov
    from pipeline.runner import run_session

    p = (params or Params()).model_copy(deep=True)
    p.tracker.kind = kind  # type: ignore[assignment]
    p.predictor.kind = "none"
    run = run_session(session, p)
    tracks = pd.DataFrame(run.tracks, columns=["t", "frame", "id", "x", "y", "status"])
    for c in ("t", "x", "y"):
        tracks[c] = tracks[c].astype(float)
    gt_csv = session / "ground_truth.csv"
    s = evaluate(tracks, load_ground_truth(gt_csv), 0.5, session_fov(gt_csv)).as_dict()
    res = {k: (round(s[k], 4) if isinstance(s[k], float) else s[k]) for k in SCORE_KEYS}
    res["fps"] = round(run.n_frames / run.wall_s, 1)
    return res


def scene_sessions(root: Path = SAMPLES) -> list[Path]:
    """Session folders under ``root`` that have a ground_truth.csv, sorted by name."""
    if not root.is_dir():
        return []
    return sorted(p for p in root.iterdir() if (p / "ground_truth.csv").is_file())


def bench(args: argparse.Namespace) -> dict[str, Any]:
    res: dict[str, Any] = {}
    default = TrackerParams()
    params: Params | None = None
    if getattr(args, "params", None):
        from pipeline.detect.profiles import load_params_arg

        params = load_params_arg(args.params)
        c, w = time_tracker(params.tracker, seed=args.seed)
        res["track_ms_per_frame_10_tracks_params"] = {"cpu_ms": round(c, 4), "wall_ms": round(w, 4)}
    timed = {
        kind: time_tracker(TrackerParams(kind=kind), seed=args.seed)  # type: ignore[arg-type]
        for kind in ("nearest", "kalman")
    }
    res["track_ms_per_frame_10_tracks"] = round(timed[default.kind][0], 4)
    res["track_ms_per_frame_10_tracks_by_kind"] = {
        kind: {"cpu_ms": round(c, 4), "wall_ms": round(w, 4)} for kind, (c, w) in timed.items()
    }
    lab = SAMPLES / "lab"
    if lab.is_dir():
        res["pipeline_fps"] = round(pipeline_fps(lab, args.frames), 2)
    else:
        res["pipeline_fps"] = None
        res["pipeline_fps_note"] = f"{lab} is missing"
    if args.only and "tracking" in args.only:
        table: dict[str, dict[str, Any]] = {}
        given = getattr(args, "sessions", None)
        sessions = [Path(s) for s in given] if given else scene_sessions()
        for session in sessions:
            if not (session / "ground_truth.csv").is_file():
                raise SystemExit(f"bench: {session} has no ground_truth.csv to score against")
            name = session.name if session.name not in table else str(session)
            table[name] = {kind: score_session(session, kind, params) for kind in ("nearest", "kalman")}
        res["tracking_scenes"] = table
        if params is not None:
            res["tracking_params"] = str(args.params)
    return res
