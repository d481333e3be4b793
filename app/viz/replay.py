"""Standalone HTML replay of a session: viser's scene serializer over a scratch server.

The frames of the shown run are drawn one by one into a private `viser.ViserServer` (never
exposed), with a sleep of the real frame interval between them; `StateSerializer.as_html()`
embeds the recording in the viser client page, which plays it offline in any browser.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Protocol

import numpy as np
import viser
from numpy.typing import NDArray

from app.viz import draw
from app.viz.quiet import viser_quiet
from app.viz.scene import SceneLayers, set_top_down_camera
from pipeline.config import SensorConfig


class ReplaySource(Protocol):
    """What a replay reads from a session viewer (`app.viz.viewer.SessionViewer`): its frame
    times (s), sensor, scene layers shown, the run's frame views and labels, the trail length
    (s), the ground truth, and the composed image of a frame."""

    @property
    def times(self) -> Sequence[float]: ...
    @property
    def sensor(self) -> SensorConfig: ...
    @property
    def scene(self) -> SceneLayers: ...
    @property
    def views(self) -> Sequence[draw.FrameView]: ...
    @property
    def labels(self) -> Mapping[int, str]: ...
    @property
    def trail_seconds(self) -> float: ...
    @property
    def _gt_tracks(self) -> Mapping[int, NDArray[np.float64]]: ...

    def _position(self, index: int) -> int | None: ...
    def _gt_history(self, t: float) -> dict[int, NDArray[np.float64]]: ...
    def compose(self, index: int) -> NDArray[np.uint8]: ...


def replay_html(viewer: ReplaySource, start: int = 0, stop: int | None = None, max_width: int = 300) -> str:
    """HTML document replaying frames [start, stop) of ``viewer``'s run with its current layers."""
    n = len(viewer.times)
    stop = n if stop is None else max(0, min(stop, n))
    start = max(0, min(start, stop))
    with viser_quiet():
        scratch = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        set_top_down_camera(scratch.initial_camera, viewer.sensor, viewport=(1200, 760), panel_px=0)
        layers = SceneLayers(scratch, viewer.sensor, jpeg_quality=75)
        layers.set_visible(viewer.scene.visible)
        layers.set_font_scale(viewer.scene.font_scale)
        serializer = scratch.get_scene_serializer()
        views = viewer.views
        labels = dict(viewer.labels)
        for i in range(start, stop):
            pos = viewer._position(i)
            frame = views[pos] if pos is not None else draw.FrameView(index=i, t=viewer.times[i], detections=draw.np.zeros((0, 2)))
            sd = draw.scene_draw(frame, views if pos is not None else [frame], pos or 0, labels, trail_seconds=viewer.trail_seconds, gt_history=viewer._gt_history(viewer.times[i]) if viewer._gt_tracks else None)
            layers.update(sd, draw.to_texture(viewer.compose(i), max_width=max_width))
            dt = viewer.times[i + 1] - viewer.times[i] if i + 1 < stop else viewer.sensor.frame_interval
            serializer.insert_sleep(max(0.0, dt))
        return serializer.as_html(dark_mode=True)
    finally:
        with viser_quiet():
            scratch.stop()
