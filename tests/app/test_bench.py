"""``python -m app bench``'s re-run figures: the app overhead is a CPU difference against a
serial pass of the same pipeline over the same frames, never "wall minus stage times"."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any

from app.bench import bench_rerun, synthetic_frames
from app.services import Services, UploadFile
from app.settings import Settings
from pipeline.config import SensorConfig
from pipeline.runner import FrameResult, PartialResult, Pipeline

SLEEP_S = 0.010
#: stage time the test pipeline reports on top of what it spends (ms per frame, not spent)
CLAIMED_MS = 10_000.0


class SleepyPipeline(Pipeline):
    """The real pipeline plus 10 ms of waiting (no CPU) in each half, and a frame ``total``
    that claims ``CLAIMED_MS`` more stage time than was spent. A figure built from the stage
    times ("wall per frame minus the summed stage times", the old overhead) then comes out
    near -10 s per frame on any machine that runs a frame in under 10 s, while a CPU
    difference, which never reads the stage times, is unmoved by the claim."""

    def detect_track(self, frame: Any, blurred: Any = None) -> PartialResult:
        time.sleep(SLEEP_S)
        return super().detect_track(frame, blurred)

    def finish(self, part: PartialResult) -> FrameResult:
        r = super().finish(part)
        time.sleep(SLEEP_S)
        timings = {**r.timings_ms, "total": r.timings_ms["total"] + 2 * SLEEP_S * 1e3 + CLAIMED_MS}
        return dataclasses.replace(r, timings_ms=timings)


def test_rerun_overhead_is_a_cpu_difference_not_wall_minus_stage_times(tmp_path: Path) -> None:
    """Speed-independent: every assertion is an identity of the figures or a bound that holds
    by construction (sleeps are a lower bound of wall time; the claimed stage time is 1000x a
    frame's real cost), none a timing measured against a threshold."""
    sensor = SensorConfig.model_validate({})
    frames = synthetic_frames(12, sensor, seed=3)
    svc = Services.open(
        Settings(data_dir=tmp_path / "data", samples_dir=None, workers=1),
        pipeline_factory=lambda s, p: SleepyPipeline(s, p),
    )
    svc.start()
    try:
        sid = svc.import_upload("b", [UploadFile(f"{i:03d}.png", d) for i, d in enumerate(frames)], sensor).session.id
        out = bench_rerun(svc, sid, repeats=2)
    finally:
        svc.close()
    n = out["rerun_frames"]
    assert n == 12 and out["rerun_repeats"] == 2
    # the pipeline's own figure carries the claimed stage time: mean of per-frame totals
    assert out["rerun_pipeline_ms_per_frame"] >= CLAIMED_MS + 2 * SLEEP_S * 1e3
    # the old figure (wall per frame minus the summed stage times) is swamped by the claim ...
    old = out["rerun_median_s"] * 1e3 / n - out["rerun_pipeline_ms_per_frame"]
    assert old < -CLAIMED_MS / 2
    # ... the overhead figure is not: a CPU difference never reads the stage times
    raw = out["rerun_app_overhead_raw_ms_per_frame"]
    assert -CLAIMED_MS / 2 < raw < CLAIMED_MS / 2
    assert out["rerun_app_overhead_ms_per_frame"] == max(0.0, raw)
    # the serial pass waits both halves in a row: at least 20 ms of sleep per frame
    assert out["rerun_serial_s"] * 1e3 / n >= 2 * SLEEP_S * 1e3
    # the wall time the overlap saves is the serial minus the re-run wall, per frame
    saved = (out["rerun_serial_s"] - out["rerun_median_s"]) * 1e3 / n
    assert out["rerun_pipelining_saved_ms_per_frame"] == saved
