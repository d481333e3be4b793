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


class SleepyPipeline(Pipeline):
    """The real pipeline plus 10 ms of waiting (no CPU) in each half; the waits are counted in
    the frame's ``total`` like real stage time. A re-run overlaps the two halves on two
    threads, so its wall time per frame is well below the summed stage times."""

    def detect_track(self, frame: Any, blurred: Any = None) -> PartialResult:
        time.sleep(SLEEP_S)
        return super().detect_track(frame, blurred)

    def finish(self, part: PartialResult) -> FrameResult:
        r = super().finish(part)
        time.sleep(SLEEP_S)
        timings = {**r.timings_ms, "total": r.timings_ms["total"] + 2 * SLEEP_S * 1e3}
        return dataclasses.replace(r, timings_ms=timings)


def test_rerun_overhead_is_not_negative_from_overlapping_stages(tmp_path: Path) -> None:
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
    # the old figure, wall per frame minus the summed stage times, is negative here (~ -10 ms)
    old = out["rerun_median_s"] * 1e3 / n - out["rerun_pipeline_ms_per_frame"]
    assert old < 0
    # the serial pass waits both halves in a row: >= 20 ms per frame
    assert out["rerun_serial_s"] * 1e3 / n >= 2 * SLEEP_S * 1e3
    # the re-run overlaps them: it saves wall time against the serial pass
    assert out["rerun_pipelining_saved_ms_per_frame"] > 0  # sleeps overlap without needing CPU
    # what the app adds in CPU (JSON, SQLite, hand-offs) for these tiny results: small, >= 0
    assert out["rerun_app_overhead_ms_per_frame"] == max(0.0, out["rerun_app_overhead_raw_ms_per_frame"])
    assert 0.0 <= out["rerun_app_overhead_ms_per_frame"] < 5.0
    assert out["rerun_app_overhead_raw_ms_per_frame"] > -2.0
