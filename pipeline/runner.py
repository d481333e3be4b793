"""`Pipeline`: the one way to run detect -> track -> predict over frames.

The CLI, the benchmarks and the app all use it. It holds the three stage states and calls the
pure per-frame steps; the protection positions for the next frame come from the tracker.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field

import numpy as np

from pipeline.config import Params, SensorConfig
from pipeline.detect.step import DetectState, detect_step, init_detect_state
from pipeline.frames import Frame
from pipeline.predict.api import make_predictor
from pipeline.predict.types import History, Predictor
from pipeline.track.step import TrackState, init_track_state, track_step
from pipeline.types import FrameResult, Prediction


@dataclass
class _TrackLog:
    t: list[float] = field(default_factory=list)
    x: list[float] = field(default_factory=list)
    y: list[float] = field(default_factory=list)
    vx: list[float] = field(default_factory=list)
    vy: list[float] = field(default_factory=list)


class Pipeline:
    """Stateful wrapper over the pure steps: ``process(frame) -> FrameResult``."""

    def __init__(self, sensor: SensorConfig, params: Params, predictor: Predictor | None = None):
        self.sensor = sensor
        self.params = params
        self.detect_state: DetectState = init_detect_state(sensor, params.detect)
        self.track_state: TrackState = init_track_state(params.tracker)
        self.predictor: Predictor | None = (
            predictor if predictor is not None else make_predictor(params.predictor)
        )
        self._protected = np.zeros((0, 2), dtype=np.float64)
        self._protect_radius = params.tracker.protect_radius_m
        self._logs: dict[int, _TrackLog] = {}
        self._history_len = 64

    def process(self, frame: Frame) -> FrameResult:
        """Run one frame through detection, tracking and prediction."""
        t0 = time.perf_counter()
        self.detect_state, det = detect_step(
            self.detect_state,
            frame,
            self.params.detect,
            self.sensor,
            self._protected,
            self._protect_radius,
        )
        t1 = time.perf_counter()
        self.track_state, out = track_step(self.track_state, det.detections, frame.t, self.params.tracker)
        self._protected = out.protected_xy
        self._protect_radius = out.protect_radius_m
        t2 = time.perf_counter()
        predictions = self._predict(out.tracks)
        t3 = time.perf_counter()
        timings = dict(det.timings_ms)
        timings.update(
            detect=(t1 - t0) * 1e3, track=(t2 - t1) * 1e3, predict=(t3 - t2) * 1e3, total=(t3 - t0) * 1e3
        )
        return FrameResult(
            index=frame.index,
            t=frame.t,
            name=frame.name,
            detection=det,
            tracks=out.tracks,
            predictions=predictions,
            timings_ms=timings,
        )

    def run(self, frames: Iterable[Frame]) -> Iterator[FrameResult]:
        """Process frames in order, yielding one result per frame."""
        for frame in frames:
            yield self.process(frame)

    def _predict(self, tracks: tuple) -> dict[int, Prediction]:  # type: ignore[type-arg]
        live = {tr.id for tr in tracks}
        for dead in [k for k in self._logs if k not in live]:
            del self._logs[dead]
        hit = [tr for tr in tracks if tr.status == "confirmed"]
        for tr in hit:
            log = self._logs.setdefault(tr.id, _TrackLog())
            log.t.append(tr.t)
            log.x.append(tr.x)
            log.y.append(tr.y)
            log.vx.append(tr.vx)
            log.vy.append(tr.vy)
            if len(log.t) > self._history_len:
                for seq in (log.t, log.x, log.y, log.vx, log.vy):
                    del seq[0]
        if self.predictor is None or not hit:
            return {}
        histories = [
            History(
                t=np.asarray(self._logs[tr.id].t),
                x=np.asarray(self._logs[tr.id].x),
                y=np.asarray(self._logs[tr.id].y),
                vx=np.asarray(self._logs[tr.id].vx),
                vy=np.asarray(self._logs[tr.id].vy),
            )
            for tr in hit
        ]
        xy = self.predictor.predict(histories)
        h = self.predictor.horizon_s
        return {
            tr.id: Prediction(track_id=tr.id, x=float(xy[i, 0]), y=float(xy[i, 1]), horizon_s=h)
            for i, tr in enumerate(hit)
        }
