"""Scripted detections for tracker tests."""

from __future__ import annotations

from collections.abc import Sequence

from pipeline.detect.types import Detection, MetreBox
from pipeline.track.params import TrackerParams
from pipeline.track.step import init_track_state, track_step
from pipeline.track.types import TrackOutput


def det(x: float, y: float) -> Detection:
    """A 0.3 m detection centred at (x, y) metres."""
    return Detection(
        x=x, y=y, n_points=100, extent_m=0.3, box_m=MetreBox(x - 0.15, y - 0.15, x + 0.15, y + 0.15)
    )


def run(
    frames: Sequence[Sequence[tuple[float, float]]],
    params: TrackerParams,
    times: Sequence[float] | None = None,
) -> list[TrackOutput]:
    """Feed scripted frames (lists of (x, y)) through the pure step; one output per frame."""
    ts = list(times) if times is not None else [0.25 * k for k in range(len(frames))]
    state = init_track_state(params)
    outs: list[TrackOutput] = []
    for xy, t in zip(frames, ts, strict=True):
        state, out = track_step(state, [det(x, y) for x, y in xy], t, params)
        outs.append(out)
    return outs


def ids_at(out: TrackOutput) -> dict[int, tuple[float, float]]:
    return {tr.id: (tr.x, tr.y) for tr in out.tracks}
