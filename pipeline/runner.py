"""`Pipeline`: the one way to run detect -> track -> predict over frames.

The CLI, the benchmarks and the app all use it. It holds the three stage states and calls the
pure per-frame steps (`detect_step`, `track_step`, `predict_step`); the protection positions
for the next frame come from the tracker. `run_session` runs it offline over a recorded session and collects the CSV rows that
`write_session_outputs` writes (``detections.csv``, ``tracks.csv``, ``summary.json``).
"""

from __future__ import annotations

import csv
import json
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from pipeline.config import Params, SensorConfig
from pipeline.detect.step import DetectState, blur_image, detect_step, init_detect_state
from pipeline.detect.types import DetectionResult
from pipeline.frames import Frame, check_frame_time, frame_label, open_session
from pipeline.outputs import check_output_folder, replace_on_success
from pipeline.predict.api import make_predictor
from pipeline.predict.step import PredictState, init_predict_state, predict_step
from pipeline.predict.types import Predictor
from pipeline.track.step import TrackState, init_track_state, track_step
from pipeline.track.types import Track
from pipeline.types import FrameResult


@dataclass(frozen=True)
class PartialResult:
    """One frame after detection and tracking, before prediction (`Pipeline.detect_track`).

    detect_ms / track_ms: wall milliseconds of the two stages.
    """

    frame: Frame
    detection: DetectionResult
    tracks: tuple[Track, ...]
    detect_ms: float
    track_ms: float


class Pipeline:
    """Stateful wrapper over the pure steps: ``process(frame) -> FrameResult``.

    ``sensor``: the sensor configuration the frames come from; ``params``: the root params (a
    deep copy is kept, so changing the caller's object later changes nothing here);
    ``predictor``: the +1 s predictor to use, or None for the one ``params.predictor``
    describes (``kind = "none"`` for no prediction). Frames must come in increasing time
    order; a frame that is refused (`pipeline.frames.FrameError`: wrong image, or a time not
    after the previous frame's) leaves every state as it was. `reset` starts afresh (e.g.
    after the sensor's clock restarted).
    """

    def __init__(self, sensor: SensorConfig, params: Params, predictor: Predictor | None = None):
        self.sensor = sensor
        self.params = params.model_copy(deep=True)
        self.predictor: Predictor | None = (
            predictor if predictor is not None else make_predictor(self.params.predictor)
        )
        self.reset()

    def reset(self) -> None:
        """Forget every frame seen: fresh detection, tracker and prediction states (track IDs
        start from 1 again). The predictor is kept: its caches of per-track states are keyed
        by track ID and last row, which later frames match only for an identical history."""
        self.detect_state: DetectState = init_detect_state(self.sensor, self.params.detect)
        fov = (*self.sensor.fov_x, *self.sensor.fov_y)
        self.track_state: TrackState = init_track_state(self.params.tracker, fov)
        self.predict_state: PredictState = init_predict_state()
        self._protected = np.zeros((0, 2), dtype=np.float64)
        self._protect_radius = self.params.tracker.protect_radius_m

    def process(self, frame: Frame) -> FrameResult:
        """Run one frame through detection, tracking and prediction."""
        return self.finish(self.detect_track(frame))

    def blur(self, frame: Frame) -> NDArray[np.uint8]:
        """The frame's blurred image (stateless; may run on another thread, ahead)."""
        return blur_image(frame.image, self.params.detect)

    def detect_track(self, frame: Frame, blurred: NDArray[np.uint8] | None = None) -> PartialResult:
        """Detection and tracking of one frame (the part the next frame depends on).

        Call `finish` on the results in the same order to add the predictions; the two halves
        may run on different threads (prediction never feeds back into detection), so frame
        i's prediction can overlap frame i+1's detection. ``process`` = ``finish(detect_track)``.
        ``blurred``: this frame's `blur` computed beforehand (e.g. on a prefetch thread).
        """
        check_frame_time(frame.t, frame_label(frame.name, frame.index), self.track_state.t)
        t0 = time.perf_counter()
        detect_state, det = detect_step(
            self.detect_state,
            frame,
            self.params.detect,
            self.sensor,
            self._protected,
            self._protect_radius,
            blurred=blurred,
        )
        t1 = time.perf_counter()
        track_state, out = track_step(self.track_state, det.detections, frame.t, self.params.tracker)
        t2 = time.perf_counter()
        # only now, with both steps through: a refused frame changes nothing
        self.detect_state, self.track_state = detect_state, track_state
        self._protected = out.protected_xy
        self._protect_radius = out.protect_radius_m
        return PartialResult(frame, det, out.tracks, (t1 - t0) * 1e3, (t2 - t1) * 1e3)

    def finish(self, part: PartialResult) -> FrameResult:
        """Prediction for a `detect_track` result (in frame order): the full `FrameResult`."""
        t2 = time.perf_counter()
        self.predict_state, predictions = predict_step(self.predict_state, part.tracks, self.predictor)
        t3 = time.perf_counter()
        timings = dict(part.detection.timings_ms)
        predict_ms = (t3 - t2) * 1e3
        timings.update(
            detect=part.detect_ms, track=part.track_ms, predict=predict_ms,
            total=part.detect_ms + part.track_ms + predict_ms,
        )
        frame = part.frame
        return FrameResult(
            index=frame.index,
            t=frame.t,
            name=frame.name,
            detection=part.detection,
            tracks=part.tracks,
            predictions=predictions,
            timings_ms=timings,
        )

    def run(self, frames: Iterable[Frame]) -> Iterator[FrameResult]:
        """Process frames in order, yielding one result per frame."""
        for frame in frames:
            yield self.process(frame)

DETECTION_COLUMNS: tuple[str, ...] = (
    "frame", "t", "band", "x", "y", "n_points", "extent_m", "x0", "y0", "x1", "y1", "liveness",
)
TRACK_COLUMNS: tuple[str, ...] = (
    "t", "frame", "id", "x", "y", "vx", "vy", "v", "status", "x_pred_1s", "y_pred_1s",
)


def _f(v: float, nd: int = 4) -> str:
    return f"{v:.{nd}f}"


def detection_rows(result: FrameResult) -> list[dict[str, str | int]]:
    """One CSV row per detection of a frame (columns `DETECTION_COLUMNS`; metres, seconds;
    ``liveness`` in grey levels, empty when not measured)."""
    rows: list[dict[str, str | int]] = []
    for d in result.detection.detections:
        b = d.box_m
        rows.append(
            {
                "frame": result.index, "t": _f(result.t), "band": d.band, "x": _f(d.x),
                "y": _f(d.y), "n_points": d.n_points, "extent_m": _f(d.extent_m),
                "x0": _f(b.x0), "y0": _f(b.y0), "x1": _f(b.x1), "y1": _f(b.y1),
                "liveness": "" if d.liveness is None else _f(d.liveness, 2),
            }
        )
    return rows


def track_rows(result: FrameResult) -> list[dict[str, str | int]]:
    """One CSV row per confirmed track of a frame (columns `TRACK_COLUMNS`).

    ``x_pred_1s``/``y_pred_1s`` hold the predictor's forecast for tracks hit this frame and are
    empty for coasting tracks or when no predictor runs.
    """
    rows: list[dict[str, str | int]] = []
    for tr in result.tracks:
        pred = result.predictions.get(tr.id) if tr.status == "confirmed" else None
        rows.append(
            {
                "t": _f(result.t), "frame": result.index, "id": tr.id, "x": _f(tr.x),
                "y": _f(tr.y), "vx": _f(tr.vx), "vy": _f(tr.vy), "v": _f(tr.v),
                "status": tr.status,
                "x_pred_1s": _f(pred.x) if pred is not None else "",
                "y_pred_1s": _f(pred.y) if pred is not None else "",
            }
        )
    return rows


@dataclass(frozen=True)
class SessionRun:
    """What `run_session` collected: CSV rows, per-stage mean timings and counts.

    detections / tracks: rows as `detection_rows` / `track_rows` give them. timings_ms: mean
    milliseconds per frame of each stage. wall_s: total wall time (s).
    """

    n_frames: int
    detections: list[dict[str, str | int]]
    tracks: list[dict[str, str | int]]
    timings_ms: dict[str, float]
    wall_s: float
    predictor: str | None

    @property
    def track_ids(self) -> list[int]:
        return sorted({int(r["id"]) for r in self.tracks})


def run_session(
    path: str | Path,
    params: Params,
    sensor: SensorConfig | None = None,
    predictor: Predictor | None = None,
    limit: int | None = None,
    progress: bool = False,
    on_result: Callable[[FrameResult], None] | None = None,
) -> SessionRun:
    """Run detection + tracking (+ prediction) over a recorded session, offline.

    Parameters
    ----------
    path : a session folder (with ``frames/`` and optional ``session.json``), a folder of PNGs
        or a zip of them (see `pipeline.frames.open_session`).
    params : pipeline parameters. sensor : overrides the session's sensor config.
    predictor : overrides ``make_predictor(params.predictor)``. limit : first N frames only.
    progress : draw a tqdm progress bar on stderr. on_result : called with every FrameResult
        (results are not kept, they hold full image layers).
    """
    from tqdm import tqdm

    source = open_session(path, sensor)
    pipe = Pipeline(source.sensor, params, predictor)
    n_total = len(source) if limit is None else min(limit, len(source))
    det_rows: list[dict[str, str | int]] = []
    trk_rows: list[dict[str, str | int]] = []
    sums: dict[str, float] = {}
    n = 0
    t0 = time.perf_counter()
    with tqdm(total=n_total, file=sys.stderr, disable=not progress, unit="frame") as bar:
        for frame in source:
            if n >= n_total:
                break
            res = pipe.process(frame)
            det_rows.extend(detection_rows(res))
            trk_rows.extend(track_rows(res))
            for k, v in res.timings_ms.items():
                sums[k] = sums.get(k, 0.0) + v
            if on_result is not None:
                on_result(res)
            n += 1
            bar.update(1)
    wall = time.perf_counter() - t0
    return SessionRun(
        n_frames=n,
        detections=det_rows,
        tracks=trk_rows,
        timings_ms={k: v / max(n, 1) for k, v in sums.items()},
        wall_s=wall,
        predictor=None if pipe.predictor is None else pipe.predictor.name,
    )


def write_csv(path: Path, columns: Sequence[str], rows: Iterable[dict[str, str | int]]) -> None:
    """Write rows (dicts keyed by column) as CSV with a header."""
    with path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=list(columns))
        w.writeheader()
        w.writerows(rows)


def write_session_outputs(
    run: SessionRun, out_dir: str | Path, params: Params, session: str | Path
) -> dict[str, object]:
    """Write ``detections.csv``, ``tracks.csv`` and ``summary.json`` to ``out_dir``.

    Returns the summary (params, counts, timings).
    """
    out = check_output_folder(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    for name, columns, rows in (
        ("detections.csv", DETECTION_COLUMNS, run.detections),
        ("tracks.csv", TRACK_COLUMNS, run.tracks),
    ):
        with replace_on_success(out / name) as tmp:
            write_csv(tmp, columns, rows)
    n_coast = sum(1 for r in run.tracks if r["status"] == "coasting")
    summary: dict[str, object] = {
        "session": str(session),
        "params": params.model_dump(mode="json"),
        "predictor": run.predictor,
        "counts": {
            "frames": run.n_frames,
            "detections": len(run.detections),
            "track_rows": len(run.tracks),
            "coasting_rows": n_coast,
            "track_ids": len(run.track_ids),
        },
        "timings": {
            "wall_s": round(run.wall_s, 3),
            "fps": round(run.n_frames / run.wall_s, 2) if run.wall_s > 0 else None,
            "mean_ms_per_frame": {k: round(v, 3) for k, v in sorted(run.timings_ms.items())},
        },
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    return summary
