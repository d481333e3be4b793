"""The tracker interface: one pure step per frame, dispatched on ``params.kind``.

``init_track_state(params) -> TrackState`` and
``track_step(state, detections, t, params) -> (TrackState, TrackOutput)``; `Tracker` is the thin
stateful wrapper over them.
"""

from __future__ import annotations

from collections.abc import Sequence

from pipeline.detect.types import Detection
from pipeline.track.kalman import KalmanState, init_kalman_state, kalman_step
from pipeline.track.nearest import NearestState, init_nearest_state, nearest_step
from pipeline.track.params import TrackerParams
from pipeline.track.types import TrackOutput

TrackState = NearestState | KalmanState


Fov = tuple[float, float, float, float]


def init_track_state(params: TrackerParams, fov: Fov | None = None) -> TrackState:
    """An empty tracker state of the kind ``params.kind``; ``fov`` (x_min, x_max, y_min, y_max)
    m is the sensor's field of view (the kalman tracker retires tracks that walk out of it,
    ``exit_margin_m``; None = unknown)."""
    if params.kind == "nearest":
        return init_nearest_state()
    return init_kalman_state(fov)


def track_step(
    state: TrackState, detections: Sequence[Detection], t: float, params: TrackerParams
) -> tuple[TrackState, TrackOutput]:
    """Advance the tracker by one frame.

    Parameters
    ----------
    state : the previous state (from `init_track_state` or the last call), never mutated.
    detections : this frame's consolidated detections (positions in metres).
    t : this frame's time in seconds; must increase from frame to frame (gaps allowed).
    params : the tracker parameters; ``params.kind`` must match the state's kind.

    Returns
    -------
    The new state and a `TrackOutput` (confirmed tracks, tentative positions (K, 2) m, and the
    positions (P, 2) m and radius to protect in PaTS on the next frame).
    """
    if params.kind == "nearest":
        if not isinstance(state, NearestState):
            raise TypeError(f"tracker kind 'nearest' got a {type(state).__name__}")
        return nearest_step(state, detections, t, params.nearest)
    if not isinstance(state, KalmanState):
        raise TypeError(f"tracker kind 'kalman' got a {type(state).__name__}")
    return kalman_step(state, detections, t, params.kalman)


class Tracker:
    """Stateful wrapper: ``update(detections, t) -> TrackOutput``."""

    def __init__(self, params: TrackerParams, fov: Fov | None = None) -> None:
        self.params = params
        self.fov = fov
        self.state: TrackState = init_track_state(params, fov)

    def update(self, detections: Sequence[Detection], t: float) -> TrackOutput:
        self.state, out = track_step(self.state, detections, t, self.params)
        return out

    def reset(self) -> None:
        self.state = init_track_state(self.params, self.fov)
