"""The speed paths of the front-end give exactly what the plain formulations give."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

from pipeline.config import SensorConfig
from pipeline.detect import boundary, pats
from pipeline.detect.bench import synthetic_session
from pipeline.detect.dbscan import dbscan_grid, dbscan_grid_flat
from pipeline.detect.params import DetectParams
from pipeline.detect.step import (
    _add_foreground,
    band_clusters,
    blur_image,
    detect_step,
    init_detect_state,
)
from pipeline.frames import Frame
from pipeline.geometry import pixel_grid_m


def _dilate_ref(red: np.ndarray, rim: int) -> np.ndarray:
    if rim <= 0:
        return red
    el = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * rim + 1, 2 * rim + 1))
    return cv2.dilate(red.astype(np.uint8), el) > 0


def test_rim_test_on_blue_pixels_equals_cv2_dilate(rng: np.random.Generator) -> None:
    for _ in range(60):
        h, w = int(rng.integers(1, 90)), int(rng.integers(1, 160))
        rim = int(rng.choice([0, 1, 2, 5, 20, 33]))
        blue = rng.random((h, w)) < rng.uniform(0.0, 0.3)
        red = (rng.random((h, w)) < rng.uniform(0.0, 0.03)) & ~blue
        ys, xs = np.nonzero(blue)
        assert np.array_equal(boundary.rim_hits(red, ys, xs, rim), _dilate_ref(red, rim)[ys, xs])
        excl = rng.random((h, w)) < 0.1
        also = rng.random((h, w)) < 0.8
        ref = blue & ~_dilate_ref(red, rim) & ~excl & also
        box = boundary.PixelBox(0, 0, w // 3, h // 2)
        ref[box.row0 : box.row1 + 1, box.col0 : box.col1 + 1] = False
        mask, flat = boundary.candidate_pixels(blue, red, rim, [box], excl, also)
        assert np.array_equal(mask, ref) and np.array_equal(flat, np.flatnonzero(ref))


def test_dbscan_from_flat_indices_equals_mask_version(rng: np.random.Generator) -> None:
    for _ in range(12):
        h, w = int(rng.integers(5, 90)), int(rng.integers(5, 150))
        m = rng.random((h, w)) < rng.uniform(0.01, 0.5)
        for k, ms in ((225, 15), (20, 4)):
            a, b = dbscan_grid(m, k, ms), dbscan_grid_flat(np.flatnonzero(m), w, k, ms)
            assert a.n_clusters == b.n_clusters
            for f in ("rows", "cols", "labels", "core"):
                assert np.array_equal(getattr(a, f), getattr(b, f))


def test_held_pixels_as_indices_equal_the_mask_update(rng: np.random.Generator) -> None:
    s = rng.integers(0, 11, (40, 60)).astype(np.uint8)
    fg = rng.random((40, 60)) < 0.4
    held = rng.random((40, 60)) < 0.2
    plain = np.where(fg, np.minimum(s.astype(int) + 1, 10), np.where(held, s, np.maximum(s.astype(int) - 1, 0)))
    assert np.array_equal(pats.update_scores(s, fg, held, 10), plain)
    assert np.array_equal(pats.update_scores_idx(s, fg, np.flatnonzero(held), 10), plain)


def test_noise_counters_fold_past_255_frames(sensor: SensorConfig, rng: np.random.Generator) -> None:
    # the counters on a small patch (the fold does not depend on the image size)
    state = replace(
        init_detect_state(sensor, DetectParams()),
        fg_base=np.zeros((6, 7), dtype=np.int32),
        fg_recent=np.zeros((6, 7), dtype=np.uint8),
    )
    total = np.zeros((6, 7), dtype=np.int32)
    for _ in range(600):
        fg = rng.random(total.shape) < 0.5
        fg[0, 0] = True
        base, recent, n = _add_foreground(state, fg)
        state = replace(state, fg_base=base, fg_recent=recent, fg_recent_frames=n)
        total += fg
    assert np.array_equal(state.fg_counts, total) and state.fg_counts[0, 0] == 600


def test_lazy_layers_and_cluster_reuse(sensor: SensorConfig) -> None:
    params = DetectParams()
    frames = synthetic_session(5, sensor, np.random.default_rng(3))
    x, y = pixel_grid_m(sensor)
    static = np.where((np.abs(np.hypot(x, y) - 2.5) < 0.08) & (x > 0.0), 220, 0).astype(np.uint8)
    frames += [Frame(5 + i, 0.25 * (5 + i), static, f"s{i}") for i in range(12)]
    state = init_detect_state(sensor, params)
    hits = 0
    for f in frames:
        prev_cache = state.red_cache
        state, res = detect_step(state, f, params, sensor, None)
        assert not res.layers.made("red_mask")  # nothing made until asked
        thr = res.otsu_threshold
        assert np.array_equal(res.otsu_mask, res.blurred > thr)
        assert np.array_equal(res.foreground, (res.blurred > thr) & ~state.geometry.near_field)
        assert np.array_equal(res.red_mask, res.scores >= 5)
        assert np.array_equal(res.blue_mask, (res.scores >= 1) & (res.scores < 5))
        assert not (res.candidate_mask & ~res.blue_mask).any()
        shape = res.scores.shape
        fresh, _ = band_clusters(np.flatnonzero(res.red_mask), shape, params.red, "red", sensor, None)
        assert [(c.x, c.y, c.extent_m, c.box_px) for c in fresh] == [
            (c.x, c.y, c.extent_m, c.box_px) for c in state.red_cache.clusters  # type: ignore[union-attr]
        ]
        hits += state.red_cache is prev_cache
    assert hits >= 3  # the static scene's red pixels stop changing once the scores saturate


def test_precomputed_blur_gives_the_same_frames(sensor: SensorConfig) -> None:
    """A blur computed ahead (`blur_image`, as a batch run's prefetch thread does) gives
    exactly the frames `detect_step` gives when it blurs itself; a wrong-sized one is refused."""
    params = DetectParams()
    frames = synthetic_session(8, sensor, np.random.default_rng(5))
    a = b = init_detect_state(sensor, params)
    protect = np.array([[0.5, 2.0]])
    for f in frames:
        a, ra = detect_step(a, f, params, sensor, protect)
        b, rb = detect_step(b, f, params, sensor, protect, blurred=blur_image(f.image, params))
        assert np.array_equal(ra.blurred, rb.blurred)
        assert np.array_equal(ra.scores, rb.scores)
        assert [(d.x, d.y, d.n_points) for d in ra.detections] == [(d.x, d.y, d.n_points) for d in rb.detections]
    assert np.array_equal(a.scores, b.scores)
    with pytest.raises(ValueError, match="precomputed blur"):
        detect_step(a, frames[0], params, sensor, None, blurred=np.zeros((10, 10), np.uint8))
