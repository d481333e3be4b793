"""Scene writer: copies `app.viz.draw` arrays into viser scene handles (no computation here).

`SceneLayers` owns one handle per layer under ``/map/...``; `update` sets the image, segments,
points, arrows and labels of one frame inside one ``atomic()`` batch, and `set_visible`
toggles layers. It writes to one scope: a client's own scene (``client.scene``: that browser
only) or a whole server's (the replay's scratch server).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import numpy as np
import viser
from numpy.typing import NDArray

from app.viz.draw import (
    ALL_LAYERS,
    DEFAULT_ON,
    Label,
    Points,
    SceneDraw,
    Segments,
    axis_ticks,
    grid_segments,
    image_placement,
    sensor_marker,
)
from pipeline.config import SensorConfig

# Which scene nodes belong to which GUI layer toggle.
SEGMENT_LAYER = {
    "red_boxes": "red_boxes",
    "occlusion": "occlusion",
    "candidates": "candidates",
    "trails": "trails",
    "predictions": "predictions",
    "ground_truth": "ground_truth",
    "selected": "ids",
    "label_leaders": "ids",
    "compare_trails": "trails",
}
POINT_LAYER = {
    "detections": "detections",
    "predictions": "predictions",
    "ground_truth": "ground_truth",
    "compare": "ids",
    "compare_a": "ids",
}
SEGMENT_THICKNESS = {
    "red_boxes": 0.015,
    "occlusion": 0.012,
    "candidates": 0.012,
    "trails": 0.03,
    "predictions": 0.015,
    "ground_truth": 0.012,
    "selected": 0.03,
    "label_leaders": 0.008,
    "compare_trails": 0.03,
}


def set_top_down_camera(target: Any, sensor: SensorConfig, viewport: tuple[int, int] = (1000, 760), panel_px: int = 410) -> None:
    """Point a camera (``server.initial_camera``) straight down at the map, framed by
    `fit_camera` for a ``viewport`` (width, height) px canvas with the GUI panel on the right.

    Scene up is +y (set by `SceneLayers`), so the map shows x to the right and y upwards.
    """
    target.fov = 0.9
    pos, look = fit_camera(viewport[0], viewport[1], sensor, panel_px=panel_px, fov=0.9)
    target.position = pos  # position first: on a client camera it drags look_at along
    target.look_at = look


def fit_camera(
    width_px: int, height_px: int, sensor: SensorConfig, panel_px: int = 400, fov: float = 0.9
) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """Camera (position, look_at) showing the whole map, axis labels included, in the part of
    a ``width_px`` x ``height_px`` canvas left of the GUI panel (``panel_px`` wide).

    ``fov`` is the vertical field of view (rad). The camera looks straight down (-z).
    """
    x0, x1 = sensor.fov_x[0] - 0.45, sensor.fov_x[1] + 0.2
    y0, y1 = -0.4, sensor.fov_y[1] + 0.35
    aspect = max(width_px, 1) / max(height_px, 1)
    usable = max(0.35, (width_px - panel_px) / max(width_px, 1))
    tan2 = 2.0 * math.tan(fov / 2.0)
    d = max((x1 - x0) / (usable * tan2 * aspect), (y1 - y0) / tan2) * 1.02
    visible_w = d * tan2 * aspect
    cx = (x0 + x1) / 2 + (1.0 - usable) / 2 * visible_w
    cy = (y0 + y1) / 2
    return (cx, cy, d), (cx, cy, 0.0)


_UNSET = object()


class SceneLayers:
    """The map scene of one session: static decorations plus per-frame layer handles."""

    def __init__(self, server: viser.ViserServer | viser.ClientHandle, sensor: SensorConfig, jpeg_quality: int = 85):
        self.server = server  # the scope written to: a whole server, or one client
        self.scene = server.scene
        self.sensor = sensor
        self.visible: set[str] = set(DEFAULT_ON)
        self.font_scale = 1.0
        self._jpeg_quality = jpeg_quality
        self._labels: dict[str, viser.LabelHandle] = {}
        self._segments: dict[str, viser.LineSegmentsHandle] = {}
        self._points: dict[str, viser.PointCloudHandle] = {}
        self._seg_n: dict[str, int] = {}
        self._pt_n: dict[str, int] = {}
        self._arrows: viser.ArrowsHandle | None = None
        self._arrow_n = 0
        # last value written per (handle id, property): unchanged values are not sent again
        # (every browser of the session would get the message, through the proxy)
        self._sent: dict[tuple[int, str], Any] = {}
        self._build_static()

    # -- static content --------------------------------------------------------------------
    def _build_static(self) -> None:
        self.scene.set_up_direction("+y")
        w, h, centre = image_placement(self.sensor)
        blank = np.zeros((self.sensor.height, self.sensor.width, 3), np.uint8)
        self.image = self.scene.add_image(
            "/map/image",
            blank,
            render_width=w,
            render_height=h,
            format="jpeg",
            jpeg_quality=self._jpeg_quality,
            cast_shadow=False,
            receive_shadow=False,
            position=centre,
        )
        grid = grid_segments(self.sensor)
        self.grid = self.scene.add_line_segments(
            "/map/grid", grid.points, grid.colors, thickness=1.0, thickness_units="screen"
        )
        marker = sensor_marker()
        self.sensor_node = self.scene.add_line_segments(
            "/map/sensor", marker.points, marker.colors, thickness=2.5, thickness_units="screen"
        )
        self.ticks = [
            self.scene.add_label(
                f"/map/axes/{lab.key}",
                lab.text,
                position=(lab.x, lab.y, 0.01),
                font_screen_scale=0.8,
                anchor="center-center",
            )
            for lab in axis_ticks(self.sensor)
        ]

    # -- per frame --------------------------------------------------------------------------
    def _set(self, handle: Any, prop: str, value: Any) -> None:
        """``handle.prop = value`` unless that is the value last written."""
        key = (id(handle), prop)
        last = self._sent.get(key, _UNSET)
        if last is not _UNSET:
            if isinstance(value, np.ndarray):
                if isinstance(last, np.ndarray) and last.shape == value.shape and last.dtype == value.dtype and np.array_equal(last, value):
                    return
            elif not isinstance(last, np.ndarray) and last == value:
                return
        setattr(handle, prop, value)
        self._sent[key] = value.copy() if isinstance(value, np.ndarray) else value

    def _forget(self, handle: Any) -> None:
        for key in [k for k in self._sent if k[0] == id(handle)]:
            del self._sent[key]

    def set_image(self, texture: NDArray[np.uint8]) -> None:
        """Set the map image (already flipped by `draw.to_texture`)."""
        self.image.image = texture

    def update(self, draw: SceneDraw, texture: NDArray[np.uint8] | None = None) -> None:
        """Write one frame's draw data into the scene in one batch."""
        with self.server.atomic():
            if texture is not None:
                self.set_image(texture)
            for key, seg in draw.segments.items():
                self._set_segments(key, seg)
            for key, pts in draw.points.items():
                self._set_points(key, pts)
            self._set_arrows(draw.arrows, draw.arrow_colors)
            self._set_labels(draw.labels)

    def _set_segments(self, key: str, seg: Segments) -> None:
        layer_on = SEGMENT_LAYER.get(key, key) in self.visible
        handle = self._segments.get(key)
        if seg.n == 0:
            self._seg_n[key] = 0
            if handle is not None:
                self._set(handle, "visible", False)
            return
        if handle is None:
            self._segments[key] = self.scene.add_line_segments(
                f"/map/layers/{key}",
                seg.points,
                seg.colors,
                thickness=SEGMENT_THICKNESS.get(key, 0.015),
                visible=layer_on,
            )
        else:
            self._set(handle, "points", seg.points)
            self._set(handle, "colors", seg.colors)
            self._set(handle, "visible", layer_on)
        self._seg_n[key] = seg.n

    def _set_points(self, key: str, pts: Points) -> None:
        layer_on = POINT_LAYER.get(key, key) in self.visible
        handle = self._points.get(key)
        if pts.n == 0:
            self._pt_n[key] = 0
            if handle is not None:
                self._set(handle, "visible", False)
            return
        if handle is None:
            self._points[key] = self.scene.add_point_cloud(
                f"/map/layers/pts_{key}",
                pts.points,
                pts.colors,
                point_size={"detections": 0.07, "compare": 0.14, "compare_a": 0.14}.get(key, 0.09),
                point_shape="circle",
                point_shading="flat",
                precision="float32",
                visible=layer_on,
            )
        else:
            self._set(handle, "points", pts.points)
            self._set(handle, "colors", pts.colors)
            self._set(handle, "visible", layer_on)
        self._pt_n[key] = pts.n

    def _set_arrows(self, arrows: Segments, colors: NDArray[np.uint8]) -> None:
        layer_on = "velocity" in self.visible
        self._arrow_n = arrows.n
        if arrows.n == 0:
            if self._arrows is not None:
                self._set(self._arrows, "visible", False)
            return
        if self._arrows is not None:
            # Arrow geometry is instanced per arrow; re-create when the count changes.
            if self._arrows.points.shape[0] == arrows.n:
                self._set(self._arrows, "points", arrows.points)
                self._set(self._arrows, "colors", colors)
                self._set(self._arrows, "visible", layer_on)
                return
            self._forget(self._arrows)
            self._arrows.remove()
        self._arrows = self.scene.add_arrows(
            "/map/layers/velocity",
            arrows.points,
            colors,
            shaft_radius=0.012,
            head_radius=0.04,
            head_length=0.08,
            visible=layer_on,
        )

    def _set_labels(self, labels: Iterable[Label]) -> None:
        layer_on = "ids" in self.visible
        seen: set[str] = set()
        for lab in labels:
            seen.add(lab.key)
            pos = (lab.x, lab.y, 0.02)
            handle = self._labels.get(lab.key)
            if handle is None:
                self._labels[lab.key] = self.scene.add_label(
                    f"/map/ids/{lab.key}",
                    lab.text,
                    position=pos,
                    font_screen_scale=self.font_scale,
                    anchor="bottom-center",
                    visible=layer_on,
                )
            else:
                self._set(handle, "text", lab.text)
                self._set(handle, "position", pos)
                self._set(handle, "font_screen_scale", self.font_scale)
                self._set(handle, "visible", layer_on)
        for key in [k for k in self._labels if k not in seen]:
            gone = self._labels.pop(key)
            self._forget(gone)
            gone.remove()

    # -- toggles ----------------------------------------------------------------------------
    def set_visible(self, visible: Iterable[str]) -> None:
        """Show exactly these layers (names from `draw.ALL_LAYERS`)."""
        self.visible = {v for v in visible if v in ALL_LAYERS}
        with self.server.atomic():
            for key, handle in self._segments.items():
                self._set(handle, "visible", SEGMENT_LAYER.get(key, key) in self.visible and self._seg_n.get(key, 0) > 0)
            for key, ph in self._points.items():
                self._set(ph, "visible", POINT_LAYER.get(key, key) in self.visible and self._pt_n.get(key, 0) > 0)
            if self._arrows is not None:
                self._set(self._arrows, "visible", "velocity" in self.visible and self._arrow_n > 0)
            for lh in self._labels.values():
                self._set(lh, "visible", "ids" in self.visible)

    def set_font_scale(self, scale: float) -> None:
        self.font_scale = scale
        with self.server.atomic():
            for lh in self._labels.values():
                self._set(lh, "font_screen_scale", scale)
            for th in self.ticks:
                th.font_screen_scale = 0.8 * scale
