"""Simulator figures for ``python -m pipeline bench``: rendering speed on one core."""

from __future__ import annotations

import argparse
import time
from typing import Any

import cv2
import numpy as np

from pipeline.config import SensorConfig
from pipeline.frames import encode_png
from pipeline.sim.scenes import load_scene
from pipeline.sim.session import SceneSimulator


def bench(args: argparse.Namespace) -> dict[str, Any]:
    """Frames per second of the lab scene renderer on one core (cv2 and BLAS limited to 1 thread).

    ``sim_fps``: polar field + display chain + scan conversion + ground truth per frame, from
    the process CPU time (one thread, so it is the one-core rate even on a busy machine);
    ``sim_fps_png``: the same plus PNG encoding; ``sim_fps_wall``: from wall-clock time.
    """
    from threadpoolctl import threadpool_limits

    n = max(20, min(int(getattr(args, "frames", 480)), 480))
    seed = int(getattr(args, "seed", 7))
    old = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        with threadpool_limits(limits=1):
            sensor = SensorConfig.model_validate({})
            sim = SceneSimulator(load_scene("lab"), sensor, n / sensor.frame_rate_hz + 1.0, np.random.default_rng(seed))
            for i in range(5):
                sim.render(i, i * sensor.frame_interval)
            w0, c0 = time.perf_counter(), time.process_time()
            frames = [sim.render(i, i * sensor.frame_interval) for i in range(n)]
            w1, c1 = time.perf_counter(), time.process_time()
            for f in frames:
                encode_png(f.image)
            c2 = time.process_time()
    finally:
        cv2.setNumThreads(old)
    return {
        "sim_fps": round(n / max(c1 - c0, 1e-9), 1),
        "sim_fps_png": round(n / max(c2 - c0, 1e-9), 1),
        "sim_fps_wall": round(n / max(w1 - w0, 1e-9), 1),
        "sim_frames": n,
    }
