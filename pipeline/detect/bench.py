"""Front-end benchmark: fast (grid DBSCAN) path vs the scikit-learn reference path.

Runs `detect_step` over a 480-frame session: the first ``sample_sessions/lab*`` session when
there is one, otherwise a synthetic session made here (seeded). Everything runs on one thread
(`cv2.setNumThreads(1)`). Frames are decoded before timing. ``fps`` and ``reference_fps`` are
frames per second of this process's CPU time (``time.process_time``, with every thread pool
limited to one thread: what one core delivers, not inflated by other processes on a shared
machine); ``wall_fps`` is the wall-clock figure and
``stage_ms`` the per-stage median wall-clock ms. The reference path (scikit-learn DBSCAN) is
run on the first `REFERENCE_FRAMES` frames only (it is slow); on those frames the two paths
must give identical red clusters (same pixels) and identical detections (``identical``).
``speedup`` and ``dense_speedup`` compare the same frames; dense frames hold >=
`DENSE_RED_PIXELS` red pixels. ``best_of_5_fps``: on 24 evenly spaced frames the pure step is
re-run 5 times from the same state and the least CPU time kept (see `_best_of`).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from pipeline.config import SensorConfig
from pipeline.detect.params import DetectParams
from pipeline.detect.step import detect_step, init_detect_state
from pipeline.detect.types import DetectionResult
from pipeline.frames import Frame, open_session
from pipeline.geometry import range_azimuth_grid

REFERENCE_FRAMES = 48
DENSE_RED_PIXELS = 5000
REPO = Path(__file__).resolve().parents[2]


def synthetic_session(n_frames: int, sensor: SensorConfig, rng: np.random.Generator) -> list[Frame]:
    """A synthetic session: static bright arcs (reflectors), moving blobs (pedestrians),
    near-field splash and speckle; uint8 frames of the sensor's size at its frame rate."""
    h, w = sensor.height, sensor.width
    r, th = range_azimuth_grid(sensor)
    static = np.zeros((h, w), dtype=np.float32)
    for _ in range(6):
        r0 = rng.uniform(1.3, 3.6)
        a0 = rng.uniform(-1.3, 1.0)
        a1 = a0 + rng.uniform(0.1, 0.6)
        thick = rng.uniform(0.04, 0.12)
        band = (np.abs(r - r0) < thick) & (th > a0) & (th < a1)
        ripple = 0.6 + 0.4 * np.sin(r * 180.0 + th * 40.0)
        static += np.where(band, rng.uniform(120, 220) * ripple, 0.0).astype(np.float32)
    yy, xx = np.mgrid[0:h, 0:w]
    n_walkers = 3
    pos = np.column_stack((rng.uniform(60, w - 60, n_walkers), rng.uniform(120, h - 40, n_walkers)))
    vel = rng.uniform(-6.0, 6.0, (n_walkers, 2))
    frames = []
    for i in range(n_frames):
        img = static * rng.uniform(0.85, 1.15)
        near = r < rng.uniform(0.85, 1.05)
        img = img + np.where(near, rng.uniform(60, 200, (h, w)), 0.0).astype(np.float32)
        for k in range(n_walkers):
            pos[k] += vel[k]
            for d, lim in ((0, w - 20), (1, h - 20)):
                if pos[k, d] < 20 or pos[k, d] > lim:
                    vel[k, d] = -vel[k, d]
                    pos[k, d] = min(max(pos[k, d], 20), lim)
            c0, r0_ = int(pos[k, 0]), int(pos[k, 1])
            s0, s1 = max(0, r0_ - 30), min(h, r0_ + 31)
            t0, t1 = max(0, c0 - 30), min(w, c0 + 31)
            d2 = (yy[s0:s1, t0:t1] - pos[k, 1]) ** 2 + (xx[s0:s1, t0:t1] - pos[k, 0]) ** 2
            img[s0:s1, t0:t1] += (180.0 * np.exp(-d2 / (2 * 9.0**2))).astype(np.float32)
        speck = rng.random((h, w)) < 0.002
        img = img + np.where(speck, rng.uniform(50, 255, (h, w)), 0.0).astype(np.float32)
        frames.append(
            Frame(
                index=i,
                t=i * sensor.frame_interval,
                image=np.clip(img, 0, 255).astype(np.uint8),
                name=f"synthetic[{i}]",
            )
        )
    return frames


def _session(args: argparse.Namespace) -> tuple[str, list[Frame], SensorConfig]:
    n = int(getattr(args, "frames", 480))
    seed = int(getattr(args, "seed", 7))
    labs = sorted(
        p for p in (REPO / "sample_sessions").glob("lab*") if p.is_dir() or p.suffix == ".zip"
    )
    if labs:
        src = open_session(labs[0])
        frames = []
        for f in src:
            frames.append(f)
            if len(frames) >= n:
                break
        if frames:
            return str(labs[0].relative_to(REPO)), frames, src.sensor
    sensor = SensorConfig.model_validate({})
    return (
        f"synthetic(seed={seed})",
        synthetic_session(n, sensor, np.random.default_rng(seed)),
        sensor,
    )


def _run(
    frames: list[Frame], params: DetectParams, sensor: SensorConfig
) -> tuple[list[DetectionResult], NDArray[np.float64], NDArray[np.float64]]:
    """Results, per-frame CPU seconds of this process, per-frame wall seconds."""
    state = init_detect_state(sensor, params)
    out = []
    cpu = np.zeros(len(frames))
    wall = np.zeros(len(frames))
    empty = np.zeros((0, 2))
    for i, f in enumerate(frames):
        c0, t0 = time.process_time(), time.perf_counter()
        state, res = detect_step(state, f, params, sensor, empty, 0.0)
        cpu[i] = time.process_time() - c0
        wall[i] = time.perf_counter() - t0
        out.append(res)
    return out, cpu, wall


def _best_of(
    frames: list[Frame], params: DetectParams, sensor: SensorConfig, picks: int, repeats: int
) -> tuple[float, dict[str, float]]:
    """Mean over ``picks`` evenly spaced frames of the least CPU time (ms) of ``repeats`` runs of
    the pure step on that frame from the same state: a figure that other processes' load on a
    shared machine can only inflate by preempting every repeat; also the mean of each stage's
    least wall-clock ms."""
    chosen = set(np.linspace(0, len(frames) - 1, picks).round().astype(int).tolist())
    state = init_detect_state(sensor, params)
    empty = np.zeros((0, 2))
    best = []
    stage_best: dict[str, list[float]] = {}
    for i, f in enumerate(frames):
        if i in chosen:
            runs = []
            stages: dict[str, float] = {}
            for _ in range(repeats):
                c0 = time.process_time()
                _, res = detect_step(state, f, params, sensor, empty, 0.0)
                runs.append(time.process_time() - c0)
                for k, v in res.timings_ms.items():
                    stages[k] = min(stages.get(k, np.inf), v)
            best.append(min(runs))
            for k, v in stages.items():
                stage_best.setdefault(k, []).append(v)
        state, _ = detect_step(state, f, params, sensor, empty, 0.0)
    per_stage = {k: round(float(np.mean(v)), 3) for k, v in stage_best.items()}
    return 1e3 * float(np.mean(best)), per_stage


def _same(a: DetectionResult, b: DetectionResult) -> bool:
    if a.detections != b.detections or len(a.red_clusters) != len(b.red_clusters):
        return False
    for ca, cb in zip(a.red_clusters, b.red_clusters, strict=True):
        if not (np.array_equal(ca.rows, cb.rows) and np.array_equal(ca.cols, cb.cols)):
            return False
    return len(a.candidates) == len(b.candidates)


def bench(args: argparse.Namespace) -> dict[str, Any]:
    """Figures of the detection front-end (see module docstring)."""
    from threadpoolctl import threadpool_limits

    cv2.setNumThreads(1)
    with threadpool_limits(limits=1):
        return _bench(args)


def _bench(args: argparse.Namespace) -> dict[str, Any]:
    name, frames, sensor = _session(args)
    fast = DetectParams()
    ref = fast.model_copy(
        update={
            "red": fast.red.model_copy(update={"algorithm": "sklearn"}),
            "blue": fast.blue.model_copy(update={"algorithm": "sklearn"}),
        }
    )
    load = os.getloadavg()[0]
    _run(frames[: min(8, len(frames))], fast, sensor)  # warm caches
    fast_res, fast_t, fast_wall = _run(frames, fast, sensor)
    n_ref = min(REFERENCE_FRAMES, len(frames))
    print(
        f"detect bench: {len(frames)} frames of {name}; reference path on the first {n_ref}",
        file=sys.stderr,
    )
    ref_res, ref_t, ref_wall = _run(frames[:n_ref], ref, sensor)
    identical = all(_same(a, b) for a, b in zip(fast_res[:n_ref], ref_res, strict=True))
    stages = list(fast_res[0].timings_ms) if fast_res else []
    stage_ms = {s: round(float(np.median([r.timings_ms[s] for r in fast_res])), 3) for s in stages}
    red_px = np.array([int(r.red_mask.sum()) for r in fast_res[:n_ref]])
    dense = red_px >= DENSE_RED_PIXELS

    def dbscan_ms(results: list[DetectionResult]) -> NDArray[np.float64]:
        return np.array([r.timings_ms["red_dbscan"] + r.timings_ms["blue_dbscan"] for r in results])

    best_ms, best_stage_ms = _best_of(frames, fast, sensor, picks=min(24, len(frames)), repeats=5)
    fps = len(frames) / float(fast_t.sum())
    ref_fps = n_ref / float(ref_t.sum())
    head = fast_t[:n_ref]
    out: dict[str, Any] = {
        "fps": round(fps, 1),
        "reference_fps": round(ref_fps, 2),
        "speedup": round(float(ref_t.mean() / head.mean()), 1),
        "wall_fps": round(len(frames) / float(fast_wall.sum()), 1),
        "reference_wall_fps": round(n_ref / float(ref_wall.sum()), 2),
        "stage_ms": stage_ms,
        "frontend_ms_per_frame": round(1e3 * float(fast_t.mean()), 3),
        "best_of_5_ms_per_frame": round(best_ms, 3),
        "best_of_5_fps": round(1e3 / best_ms, 1),
        "best_of_5_stage_ms": best_stage_ms,
        "dense_frames": int(dense.sum()),
        "dense_speedup": (
            round(float(ref_t[dense].mean() / head[dense].mean()), 1) if dense.any() else None
        ),
        "dense_dbscan_speedup": (
            round(
                float(dbscan_ms(ref_res)[dense].mean() / dbscan_ms(fast_res[:n_ref])[dense].mean()),
                1,
            )
            if dense.any()
            else None
        ),
        "dense_red_pixels_mean": int(red_px[dense].mean()) if dense.any() else 0,
        "identical": bool(identical),
        "frames": len(frames),
        "reference_frames": n_ref,
        "session": name,
        "threads": "one thread (cv2.setNumThreads(1), threadpool_limits(1)); fps from process CPU time",
        "load_average": round(load, 2),
    }
    return out
