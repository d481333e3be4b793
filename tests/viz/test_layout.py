"""Decluttering the map: labels without overlap (with leader lines), overlays clipped to the
field of view, the prediction circle from the forecast's spread, green for ground truth only."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from app.viz import draw, layout
from pipeline.config import SensorConfig


def _overlap(a: tuple[float, float, float, float], b: tuple[float, float, float, float]) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def test_labels_of_close_tracks_do_not_overlap_and_moved_ones_get_a_leader() -> None:
    # five tracks within 0.3 m: at 90 px/m an "ID 12 · pedestrian" label is ~1.6 m wide
    anchors = [(0.0, 1.0), (0.1, 1.05), (-0.1, 0.95), (0.05, 1.2), (0.2, 0.9)]
    texts = ["ID 1 (coast)", "ID 4 · pedestrian", "ID 5", "ID 7", "ID 12 · pedestrian"]
    spots = layout.layout_labels(anchors, texts, px_per_m=90.0)
    for a, b in itertools.combinations(spots, 2):
        assert not _overlap(a.box, b.box), (a, b)
    assert not spots[0].moved and spots[0].y == pytest.approx(1.0 + layout.LABEL_LIFT_M)
    assert all(s.moved for s in spots[1:])
    w, h = layout.label_box_m("ID 4 · pedestrian", 90.0)
    assert spots[1].box[2] - spots[1].box[0] == pytest.approx(w) and spots[1].box[3] - spots[1].box[1] == pytest.approx(h)

    tracks = tuple(draw.TrackView(id=i + 1, x=x, y=y, vx=0.0, vy=0.0) for i, (x, y) in enumerate(anchors))
    frame = draw.FrameView(index=0, t=0.0, detections=np.zeros((0, 2)), tracks=tracks)
    sd = draw.scene_draw(frame, [frame], 0, {}, px_per_m=90.0)
    assert sd.segments["label_leaders"].n == 4  # one leader per moved label, from its track
    starts = sd.segments["label_leaders"].points[:, 0, :2]
    np.testing.assert_allclose(sorted(map(tuple, starts)), sorted(anchors[1:]), atol=1e-5)
    # far apart: every label at its default spot, no leaders
    far = tuple(draw.TrackView(id=i + 1, x=-2.0 + 2.0 * i, y=2.0, vx=0.0, vy=0.0) for i in range(3))
    sd = draw.scene_draw(draw.FrameView(index=0, t=0.0, detections=np.zeros((0, 2)), tracks=far), [], 0, {}, px_per_m=90.0)
    assert sd.segments["label_leaders"].n == 0
    assert [(lab.x, lab.y) for lab in sd.labels] == [(t.x, pytest.approx(t.y + layout.LABEL_LIFT_M)) for t in far]


def test_clip_segments_cuts_at_the_edge_and_drops_outside() -> None:
    pts = np.array(
        [
            [[0.0, 1.0, 0.0], [4.0, 1.0, 0.0]],  # leaves through x = 3
            [[4.0, 1.0, 0.0], [5.0, 2.0, 0.0]],  # wholly outside
            [[-1.0, -1.0, 0.0], [1.0, 1.0, 0.0]],  # enters through y = 0 at x = 0
            [[0.5, 0.5, 0.0], [1.0, 1.0, 0.0]],  # inside
        ],
        np.float32,
    )
    cols = np.arange(4 * 2 * 3, dtype=np.uint8).reshape(4, 2, 3)
    out, oc = layout.clip_segments(pts, cols, (-3.0, 0.0, 3.0, 3.5))
    assert out.shape == (3, 2, 3)
    np.testing.assert_allclose(out[0], [[0, 1, 0], [3, 1, 0]], atol=1e-6)
    np.testing.assert_allclose(out[1], [[0, 0, 0], [1, 1, 0]], atol=1e-6)
    np.testing.assert_allclose(out[2], pts[3])
    np.testing.assert_array_equal(oc, cols[[0, 2, 3]])


def test_arrows_trails_and_predictions_stay_inside_the_field_of_view() -> None:
    sensor = SensorConfig()
    bounds = draw.fov_bounds(sensor)
    x1 = bounds[2]
    # a track 0.2 m from the right edge walking out at 1.5 m/s; its history walks along the edge
    frames = [
        draw.FrameView(index=i, t=0.25 * i, detections=np.zeros((0, 2)), tracks=(draw.TrackView(1, x1 - 0.2 - 0.05 * (3 - i), 1.0, 1.5, 0.0),))
        for i in range(4)
    ]
    now = draw.FrameView(
        index=3, t=0.75, detections=np.zeros((0, 2)), tracks=frames[-1].tracks, predictions={1: (x1 + 1.3, 1.0)}
    )
    frames[-1] = now
    sd = draw.scene_draw(now, frames, 3, {}, bounds=bounds)
    assert sd.arrows.n == 1 and sd.arrows.points[0, 1, 0] == pytest.approx(x1, abs=1e-5)  # ends at the edge
    for key in ("trails", "predictions"):
        seg = sd.segments[key]
        assert seg.n > 0 and seg.points[..., 0].max() <= x1 + 1e-5, key
    assert sd.points["predictions"].n == 0  # the +1 s point itself is outside: not drawn
    unclipped = draw.scene_draw(now, frames, 3, {})
    assert unclipped.arrows.points[0, 1, 0] == pytest.approx(x1 - 0.2 + 1.5, abs=1e-5)


def test_prediction_circle_radius_comes_from_the_spread() -> None:
    assert draw.prediction_radius(None) == 0.3
    assert draw.prediction_radius(0.2) == pytest.approx(0.49)
    assert draw.prediction_radius(0.0001) == 0.05 and draw.prediction_radius(5.0) == 2.5
    tracks = (draw.TrackView(1, 0.0, 1.0, 0.0, 0.0), draw.TrackView(2, 2.0, 2.0, 0.0, 0.0))
    frame = draw.FrameView(
        index=0, t=0.0, detections=np.zeros((0, 2)), tracks=tracks,
        predictions={1: (0.0, 1.5), 2: (2.0, 2.5)}, prediction_sigma={1: 0.2},
    )
    seg = draw.scene_draw(frame, [frame], 0, {}).segments["predictions"]
    ring = seg.points[2:, 0, :2]  # after the two link lines: circle vertices
    r1 = np.hypot(ring[:24, 0] - 0.0, ring[:24, 1] - 1.5)
    r2 = np.hypot(ring[24:, 0] - 2.0, ring[24:, 1] - 2.5)
    np.testing.assert_allclose(r1, 0.49, atol=1e-5)  # 2.45 sigma
    np.testing.assert_allclose(r2, 0.3, atol=1e-5)  # no spread: the fixed tolerance


def test_green_is_for_ground_truth_only() -> None:
    def greenish(c: tuple[int, int, int]) -> bool:
        r, g, b = c
        return g > r + 40 and g > b + 40

    assert greenish(draw.COLOR_GT)
    colours = [*draw.PALETTE, *draw.LABEL_COLORS.values(), draw.track_color(3), draw.track_color(3, "pedestrian")]
    assert not [c for c in colours if greenish(c)]
    gt_hist = {7: np.array([[0.0, 0.0, 1.0], [0.25, 0.1, 1.0], [0.5, 0.2, 1.0]])}
    frame = draw.FrameView(index=2, t=0.5, detections=np.zeros((0, 2)), gt=np.array([[7, 0.2, 1.0]]))
    gt = draw.scene_draw(frame, [frame], 0, {}, gt_history=gt_hist).segments["ground_truth"]
    assert gt.n > 0 and all(greenish(tuple(int(v) for v in c)) for c in gt.colors[:, 0, :] if c.max() > 60)


def test_two_runs_overlaid_in_their_own_colours() -> None:
    from app.viz import compare

    a_tracks = (draw.TrackView(1, 0.0, 1.0, 1.0, 0.0), draw.TrackView(2, 1.0, 2.0, 0.0, 0.0))
    hist_b = [  # B's track 5 of the walker A tracks as 1, ending at (0.0, 1.02)
        draw.FrameView(index=i, t=0.25 * i, detections=np.zeros((0, 2)), tracks=(draw.TrackView(5, -0.75 + 0.25 * i, 1.02, 1.0, 0.0),))
        for i in range(4)
    ]
    fa = draw.FrameView(index=3, t=0.75, detections=np.zeros((0, 2)), tracks=a_tracks)
    sd = draw.scene_draw(fa, [fa], 0, {}, px_per_m=90.0)
    out = compare.overlay(sd, fa, hist_b[-1], hist_b, 3, 3.0, 90.0)
    assert out.points["compare"].n == 1 and tuple(out.points["compare"].colors[0]) == compare.COLOR_B
    assert out.points["compare_a"].n == 2 and {tuple(c) for c in out.points["compare_a"].colors} == {compare.COLOR_A}
    assert out.segments["compare_trails"].n >= 3  # B's trail (3 segments) and its arrow
    assert {lab.key for lab in out.labels} == {"t1", "t2", "b5"}
    assert next(lab.text for lab in out.labels if lab.key == "b5") == "B ID 5"
    boxes = []
    for lab in out.labels:  # bottom-centre anchored boxes of the drawn labels
        w, h = layout.label_box_m(lab.text, 90.0)
        boxes.append((lab.x - w / 2, lab.y, lab.x + w / 2, lab.y + h))
    for a, b in itertools.combinations(boxes, 2):
        assert not _overlap(a, b), (a, b)
    # A's arrows are A's colour (brightness kept)
    cols = out.arrows.colors[:, 0, :].astype(float)
    assert np.allclose(cols / cols.max(axis=1, keepdims=True), np.asarray(compare.COLOR_A) / max(compare.COLOR_A), atol=0.02)
    cleared = compare.without_compare(sd)
    assert cleared.points["compare"].n == 0 and cleared.segments["compare_trails"].n == 0
