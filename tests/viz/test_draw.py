"""Draw-data functions: known geometry in, known arrays out (no browser)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.viz import draw
from app.viz.draw import FrameView, LayerImages, TrackView
from pipeline.config import SensorConfig
from pipeline.detect.calibration import polygons_mask


def _frame(index: int, t: float, tracks: tuple[TrackView, ...] = (), **kw: object) -> FrameView:
    return FrameView(index=index, t=t, detections=np.zeros((0, 2)), tracks=tracks, **kw)  # type: ignore[arg-type]


def test_box_segments_are_the_four_edges() -> None:
    seg = draw.box_segments(np.array([[0.0, 1.0, 2.0, 3.0]]), (1, 2, 3), z=0.5)
    assert seg.points.shape == (4, 2, 3)
    corners = {tuple(p[:2]) for p in seg.points.reshape(-1, 3)}
    assert corners == {(0.0, 1.0), (2.0, 1.0), (2.0, 3.0), (0.0, 3.0)}
    assert np.all(seg.points[..., 2] == 0.5)
    assert np.all(seg.colors == np.array([1, 2, 3], np.uint8))
    assert draw.box_segments(np.zeros((0, 4)), (1, 2, 3)).n == 0


def test_pixel_box_to_m_uses_pixel_edges(sensor: SensorConfig) -> None:
    # Pixel (0, 0) spans x in [-3.0, -2.99], y in [0.1, 0.11].
    assert draw.pixel_box_to_m(0, 0, 0, 0, sensor) == pytest.approx((-3.0, 0.1, -2.99, 0.11))
    assert draw.pixel_box_to_m(300, 100, 309, 199, sensor) == pytest.approx((0.0, 1.1, 0.1, 2.1))


def test_circle_segments_have_the_radius() -> None:
    seg = draw.circle_segments(np.array([[1.0, 2.0]]), 0.3, np.array([[255, 0, 255]], np.uint8), n=16)
    assert seg.n == 16
    d = np.hypot(seg.points[..., 0] - 1.0, seg.points[..., 1] - 2.0)
    assert np.allclose(d, 0.3, atol=1e-6)


def test_scene_draw_arrows_predictions_labels() -> None:
    tr = TrackView(id=7, x=1.0, y=2.0, vx=0.5, vy=-0.25)
    fr = _frame(0, 0.0, (tr,), predictions={7: (1.5, 1.75)})
    sd = draw.scene_draw(fr, [fr], 0, {7: "pedestrian"}, velocity_horizon_s=1.0, selected=7)
    # Velocity arrow from the track to where it is after 1 s.
    assert sd.arrows.n == 1
    assert sd.arrows.points[0, 0, :2] == pytest.approx((1.0, 2.0))
    assert sd.arrows.points[0, 1, :2] == pytest.approx((1.5, 1.75))
    assert tuple(sd.arrow_colors[0]) == draw.LABEL_COLORS["pedestrian"]
    # Prediction point and a 0.3 m tolerance circle around it.
    assert sd.points["predictions"].points[0, :2] == pytest.approx((1.5, 1.75))
    circle = sd.segments["predictions"].points[1:]
    assert np.allclose(np.hypot(circle[..., 0] - 1.5, circle[..., 1] - 1.75), 0.3, atol=1e-5)
    assert [lab.text for lab in sd.labels] == ["ID 7 · pedestrian"]
    assert sd.segments["selected"].n > 0


def test_trails_cover_only_the_window_and_skip_gaps() -> None:
    frames = [
        _frame(i, i * 0.25, (TrackView(id=1, x=0.1 * i, y=1.0, vx=0.4, vy=0.0),)) for i in range(20)
    ]
    hist = draw.track_histories(frames, 19, seconds=1.0)
    assert list(hist) == [1]
    assert hist[1][:, 0] == pytest.approx([3.75, 4.0, 4.25, 4.5, 4.75])  # inclusive window
    seg = draw.trail_segments(hist, {}, 1.0)
    assert seg.n == 4
    gap = {1: np.array([[0.0, 0.0, 0.0], [0.25, 0.1, 0.0], [2.0, 1.0, 0.0]])}
    assert draw.trail_segments(gap, {}, 3.0).n == 1


def test_pick_track_from_a_downward_ray() -> None:
    tracks = (TrackView(1, 0.0, 1.0, 0, 0), TrackView(2, 1.0, 2.0, 0, 0))
    assert draw.pick_track((1.1, 2.1, 5.0), (0.0, 0.0, -1.0), tracks) == 2
    assert draw.pick_track((-2.0, 3.0, 5.0), (0.0, 0.0, -1.0), tracks) is None
    # An oblique ray: from (0, 0, 2) towards (0, 1, 0).
    d = np.array([0.0, 1.0, -2.0]) / math.sqrt(5.0)
    assert draw.pick_track((0.0, 0.0, 2.0), tuple(d), tracks) == 1
    assert draw.ray_plane_hit((0, 0, 1), (1, 0, 0)) is None


def test_compose_image_layers_and_colours() -> None:
    raw = np.full((4, 5), 100, np.uint8)
    red = np.zeros((4, 5), bool)
    red[1, 1] = True
    blue = np.zeros((4, 5), bool)
    blue[2, 3] = True
    otsu = red | blue
    layers = LayerImages(otsu_mask=otsu, red_mask=red, blue_mask=blue)
    img = draw.compose_image(raw, layers, {"raw", "pats"})
    assert img.shape == (4, 5, 3) and img.dtype == np.uint8
    assert tuple(img[0, 0]) == (100, 100, 100)
    assert img[1, 1, 0] > 180 and img[1, 1, 2] < 80  # red band
    assert img[2, 3, 2] > 180 and img[2, 3, 0] < 80  # blue band
    off = draw.compose_image(raw, layers, set())
    assert not off.any()
    noise = np.zeros((4, 5), np.float32)
    noise[0, 4] = 1.0
    hm = draw.compose_image(None, None, {"noise_map"}, noise=noise)
    assert hm[0, 4].sum() > 0 and hm[3, 0].sum() == 0


def test_compose_image_table_path_matches_the_float_blend() -> None:
    """The per-pixel table used for raw + Otsu / PaTS gives the float blend's bytes exactly."""
    rng = np.random.default_rng(5)
    raw = rng.integers(0, 256, (30, 40), dtype=np.uint8)
    layers = LayerImages(
        otsu_mask=rng.random((30, 40)) < 0.5, red_mask=rng.random((30, 40)) < 0.3, blue_mask=rng.random((30, 40)) < 0.3
    )
    for vis in ({"raw"}, {"raw", "otsu"}, {"raw", "pats"}, {"raw", "otsu", "pats", "ids"}):
        fast = draw.compose_image(raw, layers, vis)
        slow = draw._compose_float(raw, layers, vis, None, None, None)
        assert fast.dtype == np.uint8 and fast.shape == (30, 40, 3)
        assert np.array_equal(fast, slow), vis


def test_noise_map_and_exclusion_mask() -> None:
    masks = np.zeros((4, 2, 2), bool)
    masks[:, 0, 0] = True
    masks[:1, 1, 1] = True
    noise = draw.noise_map(masks)
    assert noise == pytest.approx(np.array([[1.0, 0.0], [0.0, 0.25]]))
    assert draw.exclusion_mask(noise, 0.5).tolist() == [[True, False], [False, False]]
    assert draw.exclusion_mask(noise, 0.25).sum() == 2
    with pytest.raises(ValueError):
        draw.noise_map(np.zeros((0, 2, 2), bool))


def test_mask_polygons_rasterise_back_to_the_mask(sensor: SensorConfig) -> None:
    mask = np.zeros((sensor.height, sensor.width), bool)
    mask[50:120, 40:200] = True
    mask[200:260, 400:430] = True
    polys = draw.mask_polygons(mask, sensor)
    assert len(polys) == 2
    back = polygons_mask(polys, sensor)
    assert back[mask].mean() == 1.0  # every masked pixel is covered
    assert (back & ~mask).sum() <= 0.1 * mask.sum()  # with at most a one-pixel rim
    assert draw.mask_polygons(np.zeros_like(mask), sensor) == []


def test_texture_orientation_and_downsampling() -> None:
    img = np.zeros((350, 600, 3), np.uint8)
    img[0] = 255  # row 0: nearest the sensor
    tex = draw.to_texture(img)
    assert tex[0].min() == 255 and tex[-1].max() == 0
    small = draw.to_texture(img, max_width=300)
    assert small.shape == (175, 300, 3)


def test_grid_ticks_and_placement(sensor: SensorConfig) -> None:
    w, h, c = draw.image_placement(sensor)
    assert (w, h) == pytest.approx((6.0, 3.5))
    assert c == pytest.approx((0.0, 1.85, 0.0))
    grid = draw.grid_segments(sensor, step_m=1.0)
    assert grid.n == 7 + 4  # x = -3..3 and y = 0..3
    texts = {lab.text for lab in draw.axis_ticks(sensor)}
    assert {"-3 m", "0 m", "3 m", "1 m", "sensor"} <= texts


def test_live_red_detections_get_their_own_colour(sensor: SensorConfig) -> None:
    """Detections from live red clusters (a standing walker) are drawn pink, blue ones white
    (the bands as the stored JSON gives them; `view_from_result` reads the same field of the
    pipeline's `Detection`)."""
    from app.viz.adapt import view_from_json

    data = {
        "index": 3, "t": 0.75, "tracks": [],
        "detections": [{"x": 0.0, "y": 2.0, "band": "blue"}, {"x": 1.0, "y": 2.5, "band": "red"}],
    }
    fr = view_from_json(data, sensor)
    assert fr.red_detection is not None and fr.red_detection.tolist() == [False, True]
    sd = draw.scene_draw(fr, [fr], 0, {}, velocity_horizon_s=1.0, selected=None)
    cols = [tuple(c) for c in sd.points["detections"].colors]
    assert cols == [draw.COLOR_DETECTION, draw.COLOR_LIVE_RED_DETECTION]
    # an older stored frame without bands draws every detection white
    old = view_from_json({"index": 0, "t": 0.0, "detections": [{"x": 0.0, "y": 2.0}]}, sensor)
    sd = draw.scene_draw(old, [old], 0, {}, velocity_horizon_s=1.0, selected=None)
    assert [tuple(c) for c in sd.points["detections"].colors] == [draw.COLOR_DETECTION]
