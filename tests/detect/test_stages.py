"""Known answers for the individual stages."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from pipeline.config import SensorConfig
from pipeline.detect import boundary, occlusion, pats, preprocess
from pipeline.detect.clusters import extent_filter, make_cluster, oriented_extent
from pipeline.detect.consolidate import consolidate, consolidation_groups
from pipeline.detect.types import Cluster, PixelBox
from pipeline.geometry import pixel_grid_m

W, H = 600, 350


def test_blur_matches_cv2_gaussian(sensor: SensorConfig, rng: np.random.Generator) -> None:
    img = (rng.random((H, W)) ** 4 * 255).astype(np.uint8)
    fast = preprocess.blur(img, 7.0)
    ref = cv2.GaussianBlur(img, (0, 0), 7.0)
    assert preprocess.gaussian_ksize(7.0) == 43
    assert np.abs(fast.astype(int) - ref.astype(int)).max() <= 1
    assert np.array_equal(preprocess.blur(img, 7.0, exact_cv2=True), ref)
    assert np.array_equal(preprocess.blur(img, 0.0), img)


def _otsu_reference(img: np.ndarray) -> int:
    """Otsu's threshold by brute force: the first t maximising the between-class variance
    w0 w1 (mu0 - mu1)^2 of the split {<= t} / {> t} of the 256-bin histogram."""
    hist = np.bincount(img.ravel(), minlength=256).astype(np.float64)
    p = hist / hist.sum()
    levels = np.arange(256, dtype=np.float64)
    best, best_t = -1.0, 0
    for t in range(256):
        w0, w1 = p[: t + 1].sum(), p[t + 1 :].sum()
        if w0 == 0 or w1 == 0:
            continue
        mu0 = (p[: t + 1] * levels[: t + 1]).sum() / w0
        mu1 = (p[t + 1 :] * levels[t + 1 :]).sum() / w1
        var = w0 * w1 * (mu0 - mu1) ** 2
        if var > best * (1 + 1e-12):
            best, best_t = var, t
    return best_t


@pytest.mark.parametrize(("low", "high"), [(0, 200), (50, 200), (10, 11), (0, 255)])
def test_otsu_of_two_levels(low: int, high: int) -> None:
    """Two gray levels a < b: every t in [a, b) splits them alike; Otsu's threshold is the
    first of them, exactly ``a``, and the mask is exactly the ``b`` pixels."""
    img = np.full((20, 30), low, dtype=np.uint8)
    img[5:10, 5:10] = high
    thr, mask = preprocess.otsu(img)
    assert thr == float(low) == _otsu_reference(img)
    assert mask.sum() == 25 and mask[5:10, 5:10].all()


def test_otsu_matches_the_brute_force_threshold(rng: np.random.Generator) -> None:
    """Three levels 20 / 100 / 220 on 50 / 30 / 20 % of the pixels: splitting after 20 gives a
    between-class variance of 0.5 * 0.5 * (20 - 148)^2 = 4096, after 100 gives 0.8 * 0.2 *
    (50 - 220)^2 = 4624, so the threshold is 100 and the mask the 220 pixels. Random images:
    the threshold is the brute-force arg max, the mask the pixels above it."""
    img = np.zeros((10, 10), dtype=np.uint8)
    img[:, :5], img[:, 5:8], img[:, 8:] = 20, 100, 220
    thr, mask = preprocess.otsu(img)
    assert thr == 100.0 == _otsu_reference(img) and mask.sum() == 20
    for _ in range(5):
        img = np.clip(rng.normal(rng.uniform(30, 200, 3)[rng.integers(0, 3, (40, 50))], 15), 0, 255).astype(np.uint8)
        thr, mask = preprocess.otsu(img)
        assert thr == _otsu_reference(img)
        assert np.array_equal(mask, img > thr)


def test_near_field_radial_and_rows(sensor: SensorConfig) -> None:
    x, y = pixel_grid_m(sensor)
    radial = preprocess.near_field_mask(sensor, 1.0, "radial")
    assert np.array_equal(radial, np.hypot(x, y) < 1.0)
    # row 0 centre (0.105 m) at the middle column is inside; (0, 1.2 m) is outside
    assert radial[0, 300] and not radial[110, 300]
    assert radial[89, 299] and not radial[90, 299]  # y = 0.995 vs 1.005 m at x = -0.005 m
    assert not radial[0, 0]  # (-2.995, 0.105) m is 3 m away
    rows = preprocess.near_field_mask(sensor, 1.1, "rows")
    assert rows[:100].all() and not rows[100:].any()  # row 99 centre 1.095 m, row 100 1.105 m
    with pytest.raises(ValueError, match="near_field_mode"):
        preprocess.near_field_mask(sensor, 1.0, "cone")


def _square_cluster(sensor: SensorConfig, r0: int, c0: int, size: int) -> Cluster:
    rr, cc = np.mgrid[r0 : r0 + size, c0 : c0 + size]
    return make_cluster("red", rr.ravel().astype(np.int32), cc.ravel().astype(np.int32), sensor)


def test_pats_scripted_sequence_hold_and_cap(sensor: SensorConfig) -> None:
    shape = (6, 8)
    s = np.zeros(shape, dtype=np.uint8)
    fg = np.zeros(shape, dtype=bool)
    fg[1:3, 1:3] = True
    for _ in range(12):  # saturates at 10
        s = pats.update_scores(s, fg, None, 10)
    assert s[1, 1] == 10 and s[0, 0] == 0
    s = pats.update_scores(s, np.zeros(shape, bool), None, 10)
    assert s[1, 1] == 9 and s.max() == 9 and s.min() == 0
    # hold: a previous cluster of 10 pixels, 6 foreground now (60 %) -> no decrement on it
    s = np.full(shape, 5, dtype=np.uint8)
    rows = np.array([0] * 8 + [1] * 2, dtype=np.int32)
    cols = np.array(list(range(8)) + [0, 1], dtype=np.int32)
    cl = make_cluster("red", rows, cols, sensor)
    now = np.zeros(shape, dtype=bool)
    now[0, :6] = True
    held = pats.hold_mask([cl], now, 0.6)
    assert held is not None and held.sum() == 10
    s2 = pats.update_scores(s, now, held, 10)
    assert (s2[0, :6] == 6).all() and (s2[0, 6:] == 5).all() and (s2[1, :2] == 5).all()
    assert (s2[2:] == 4).all() and (s2[1, 2:] == 4).all()
    now[0, 5] = False  # 50 %: no hold
    assert pats.hold_mask([cl], now, 0.6) is None
    s3 = pats.update_scores(s, now, pats.hold_mask([cl], now, 0.6), 10)
    assert (s3[0, :5] == 6).all() and (s3[0, 5:] == 4).all()
    # cap: scores <= 4 within 0.5 m of a protected point
    full = np.full((H, W), 9, dtype=np.uint8)
    col_x = (sensor.fov_x[0] + (np.arange(W) + 0.5) * sensor.pixel_size).astype(np.float64)
    row_y = (sensor.fov_y[0] + (np.arange(H) + 0.5) * sensor.pixel_size).astype(np.float64)
    region = pats.protection_mask((H, W), col_x, row_y, np.array([[0.005, 2.005]]), 0.5)
    assert region is not None
    capped = pats.apply_cap(full.copy(), region, 4)
    # pixel (row 190, col 300) has centre (0.005, 2.005): the disc is 50 px in radius
    assert capped[190, 300] == 4 and capped[190, 350] == 4 and capped[190, 351] == 9
    assert capped[140, 300] == 4 and capped[139, 300] == 9
    assert region.sum() == sum(1 for dy in range(-50, 51) for dx in range(-50, 51) if dy * dy + dx * dx <= 2500)
    assert pats.protection_mask((H, W), col_x, row_y, np.zeros((0, 2)), 0.5) is None


def test_bands() -> None:
    s = np.arange(11, dtype=np.uint8).reshape(1, 11)
    red, blue = pats.bands(s, 5, 1)
    assert red.ravel().tolist() == [False] * 5 + [True] * 6
    assert blue.ravel().tolist() == [False] + [True] * 4 + [False] * 6


@pytest.mark.parametrize(
    ("bbox", "expected"),
    [
        # right of the midline (col0 > 299): grows rightwards from col0, down from row0
        (PixelBox(400, 100, 409, 119), PixelBox(400, 100, 417, 134)),  # w 10 -> 18, h 20 -> 35
        # left of the midline (col1 < 299): grows leftwards from col1
        (PixelBox(100, 50, 109, 59), PixelBox(92, 50, 109, 67)),
        # straddling: extra width split around the box (8 extra: 4 + 4), grows down
        (PixelBox(295, 200, 304, 209), PixelBox(291, 200, 308, 217)),
        # at the right edge: clipped to W - 1, and the height to H - 1
        (PixelBox(590, 340, 599, 349), PixelBox(590, 340, 599, 349)),
        (PixelBox(585, 300, 594, 339), PixelBox(585, 300, 599, 349)),
        # at the left edge
        (PixelBox(0, 10, 9, 19), PixelBox(0, 10, 9, 27)),
        # col0 == 299 (= x_c) is not "right of": straddles
        (PixelBox(299, 0, 308, 9), PixelBox(295, 0, 312, 17)),
        # col1 == 298 < x_c: leftward
        (PixelBox(289, 0, 298, 9), PixelBox(281, 0, 298, 17)),
    ],
)
def test_occlusion_box_geometry(bbox: PixelBox, expected: PixelBox) -> None:
    got = occlusion.occlusion_box(bbox, W, H, 3.0)
    assert got == expected
    assert got.contains(bbox)


def test_occlusion_straddle_bbox_mode_and_nested() -> None:
    bb = PixelBox(295, 200, 304, 209)
    assert occlusion.occlusion_box(bb, W, H, 3.0, "bbox") == PixelBox(295, 200, 304, 217)
    big = PixelBox(400, 100, 449, 149)  # -> (400, 100, 486, 186)
    small = PixelBox(410, 120, 419, 129)  # -> (410, 120, 427, 137), inside the big one
    other = PixelBox(100, 100, 109, 109)
    boxes = occlusion.occlusion_boxes([big, small, other, big], W, H)
    assert boxes == [PixelBox(400, 100, 486, 186), PixelBox(92, 100, 109, 117)]
    mask = occlusion.boxes_mask(boxes, (H, W))
    assert mask is not None and mask.sum() == 87 * 87 + 18 * 18
    assert occlusion.boxes_mask([], (H, W)) is None


def test_extent_accepts_and_rejects(sensor: SensorConfig) -> None:
    def line(n: int, diagonal: bool = False) -> Cluster:
        i = np.arange(n, dtype=np.int32)
        rows = 100 + i if diagonal else np.full(n, 100, dtype=np.int32)
        return make_cluster("blue", rows.astype(np.int32), (200 + i).astype(np.int32), sensor)

    assert line(31).extent_m == pytest.approx(0.30)
    assert line(21).extent_m == pytest.approx(0.20)
    assert line(22, diagonal=True).extent_m == pytest.approx(0.21 * np.sqrt(2))
    kept, removed = extent_filter([line(31), line(30), line(21)], 0.3, "red_extent")
    assert [c.n_points for c in kept] == [31]
    assert [r.cluster.n_points for r in removed] == [30, 21]
    assert all(r.stage == "red_extent" and r.reason == "extent<0.3m" for r in removed)
    kept, removed = extent_filter([line(21), line(20)], 0.2, "blue_extent")
    assert [c.n_points for c in kept] == [21] and len(removed) == 1
    # a 40 x 3 bar is elongated along x: extent 0.39 m whatever its thickness
    rr, cc = np.mgrid[0:3, 0:40]
    assert oriented_extent(cc.ravel() * 0.01, rr.ravel() * 0.01) == pytest.approx(0.39)
    assert oriented_extent(np.array([1.0]), np.array([2.0])) == 0.0


def test_cluster_centroid_and_boxes(sensor: SensorConfig) -> None:
    cl = _square_cluster(sensor, 190, 300, 11)
    assert cl.x == pytest.approx(sensor.fov_x[0] + 305.5 * 0.01)
    assert cl.y == pytest.approx(sensor.fov_y[0] + 195.5 * 0.01)
    assert cl.box_px == PixelBox(300, 190, 310, 200)
    assert cl.box_m.x0 == pytest.approx(0.0) and cl.box_m.x1 == pytest.approx(0.11)
    assert cl.box_m.y0 == pytest.approx(2.0) and cl.box_m.y1 == pytest.approx(2.11)


def test_consolidation_transitive_chain_and_representative(sensor: SensorConfig) -> None:
    def blob(x: float, y: float, n_side: int, extra_cols: int = 0) -> Cluster:
        c0 = int(round((x - sensor.fov_x[0]) / 0.01))
        r0 = int(round((y - sensor.fov_y[0]) / 0.01))
        rr, cc = np.mgrid[r0 : r0 + n_side, c0 : c0 + n_side + extra_cols]
        return make_cluster("blue", rr.ravel().astype(np.int32), cc.ravel().astype(np.int32), sensor)

    a = blob(-2.0, 1.0, 10)  # 100 px
    b = blob(-1.1, 1.0, 12)  # 144 px, 0.9 m from a
    c = blob(-0.2, 1.0, 10)  # 100 px, 0.9 m from b, 1.8 m from a
    d = blob(2.0, 3.0, 20)  # alone
    groups = consolidation_groups([a, b, c, d], 1.0)
    assert groups == [[0, 1, 2], [3]]
    kept, removed = consolidate([a, b, c, d], 1.0, [5, 6, 7, 8])
    assert kept == [1, 3]
    assert sorted(r.reason for r in removed) == ["consolidated into 6", "consolidated into 6"]
    # equal point counts: the larger extent wins (10 x 10 square vs 4 x 25 bar)
    sq = blob(0.0, 2.0, 10)
    bar = blob(0.3, 2.0, 4, extra_cols=21)
    assert sq.n_points == bar.n_points == 100 and bar.extent_m > sq.extent_m
    kept, _ = consolidate([sq, bar], 1.0)
    assert kept == [1]
    assert consolidate([], 1.0) == ([], [])


def test_rim_dilation_equals_cv2(rng: np.random.Generator) -> None:
    for rim in (1, 3, 20, 40):
        for density in (0.0005, 0.01):
            m = rng.random((97, 203)) < density
            size = 2 * rim + 1
            el = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))
            ref = cv2.dilate(m.astype(np.uint8), el) > 0
            assert np.array_equal(boundary.dilate_ellipse(m, rim), ref)
    assert boundary.ellipse_half_widths(20)[20] == 20 and boundary.ellipse_half_widths(20)[0] == 0


def test_candidate_mask_drops_rim_boxes_and_exclusion() -> None:
    blue = np.zeros((100, 200), dtype=bool)
    blue[50, :] = True
    red = np.zeros_like(blue)
    red[50, 100] = True
    blue[50, 100] = False
    boxes = np.zeros_like(blue)
    boxes[40:60, 0:10] = True
    excl = np.zeros_like(blue)
    excl[:, 190:] = True
    cand = boundary.candidate_mask(blue, red, 20, boxes, excl)
    kept_cols = set(np.flatnonzero(cand[50]).tolist())
    assert kept_cols == set(range(10, 80)) | set(range(121, 190))
