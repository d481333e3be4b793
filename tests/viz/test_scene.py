"""The scene writer against a real (headless) viser server: handles follow the draw data."""

from __future__ import annotations

import numpy as np
import pytest
import viser

from app.viz import draw
from app.viz.draw import FrameView, TrackView
from app.viz.scene import SceneLayers, fit_camera
from pipeline.config import SensorConfig


@pytest.fixture
def server() -> viser.ViserServer:
    srv = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield srv
    srv.stop()


def test_scene_layers_follow_draw_data(server: viser.ViserServer, sensor: SensorConfig) -> None:
    layers = SceneLayers(server, sensor)
    tr = (TrackView(1, 0.0, 2.0, 1.0, 0.0), TrackView(2, 1.0, 1.0, 0.0, 0.5))
    fr = FrameView(index=0, t=0.0, detections=np.array([[0.0, 2.0]]), tracks=tr, predictions={1: (1.0, 2.0)},
                   red_boxes=np.array([[-2.0, 2.0, -1.5, 2.5]]))
    img = np.zeros((sensor.height, sensor.width, 3), np.uint8)
    layers.update(draw.scene_draw(fr, [fr], 0, {}), img)
    assert set(layers._labels) == {"t1", "t2"}
    assert layers._segments["red_boxes"].points.shape == (4, 2, 3)
    assert layers._arrows is not None and layers._arrows.points.shape == (2, 2, 3)
    # Next frame: one track left, no red boxes -> label removed, layer hidden.
    fr2 = FrameView(index=1, t=0.25, detections=np.zeros((0, 2)), tracks=tr[:1])
    layers.update(draw.scene_draw(fr2, [fr, fr2], 1, {1: "noise"}))
    assert set(layers._labels) == {"t1"} and layers._labels["t1"].text == "ID 1 · noise"
    assert layers._segments["red_boxes"].visible is False
    layers.set_visible({"raw"})
    assert layers._labels["t1"].visible is False and layers._arrows.visible is False


def test_fit_camera_keeps_the_map_left_of_the_panel(sensor: SensorConfig) -> None:
    (px, py, pz), look = fit_camera(1400, 850, sensor, panel_px=400, fov=0.9)
    assert look == (px, py, 0.0) and pz > 0
    half_w = pz * np.tan(0.45) * 1400 / 850
    left, usable_right = px - half_w, px - half_w + 2 * half_w * (1000 / 1400)
    assert left <= sensor.fov_x[0] - 0.5 and usable_right >= sensor.fov_x[1]
