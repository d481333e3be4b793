"""`LayerCache`: batch runs recompute image layers; live runs take the live pipeline's results."""

from __future__ import annotations

import time
from pathlib import Path

from app.viz.adapt import decode_layers, encode_layers
from app.viz.layers import LayerCache
from pipeline.config import Params, SensorConfig
from pipeline.frames import open_session
from pipeline.types import FrameResult


def _wait(cond: object, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while not cond() and time.monotonic() < deadline:  # type: ignore[operator]
        time.sleep(0.02)


def test_live_cache_uses_fed_results_and_backfills_the_prefix(sim_session: Path, sim_results: list[FrameResult]) -> None:
    """Frames processed before the cache existed (< until) are recomputed with its own pipeline;
    later frames come only from `feed` (the live pipeline's results); both give the same layers
    as the pipeline run itself. A fed frame the worker never got (a gap) stays without layers."""
    sensor = SensorConfig()
    src = open_session(sim_session / "frames", sensor)
    frames = list(src)
    pngs = [(Path(src.folder) / n).read_bytes() for n in src.names]  # type: ignore[attr-defined]
    n = 8
    cache = LayerCache(
        sensor, Params().model_dump(mode="json"), frame_png=lambda i: pngs[i], frame_count=lambda: n,
        frame_time=lambda i: frames[i].t, live=True,
    )
    try:
        cache.set_backfill(0, 3)
        for r in sim_results[3:6]:
            cache.feed(r)
        _wait(lambda: cache.done >= 6)
        for r in sim_results[7:8]:  # frame 6 never fed: skipped
            cache.feed(r)
        _wait(lambda: cache.done >= 8)
        assert cache.error is None and cache.done == 8
        for i in (0, 1, 2, 3, 4, 5, 7):
            got, want = cache.get(i), decode_layers(encode_layers(sim_results[i]))
            assert got is not None
            assert (got.red_mask == want.red_mask).all() and (got.otsu_mask == want.otsu_mask).all()
            assert (got.blue_mask == want.blue_mask).all()
        assert cache.get(6) is None
        noise = cache.noise_map()
        assert noise is not None and noise.shape == (sensor.height, sensor.width) and float(noise.max()) <= 1.0
    finally:
        cache.stop()
