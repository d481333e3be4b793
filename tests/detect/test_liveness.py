"""Echo liveness: known answers for the measure, and the detector's live red detections."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from pipeline.config import SensorConfig
from pipeline.detect.clusters import make_cluster
from pipeline.detect.liveness import clusters_liveness, pixel_liveness
from pipeline.detect.params import DetectParams, LivenessParams
from pipeline.detect.step import Detector
from pipeline.frames import Frame
from pipeline.geometry import pixel_grid_m
from tests.detect.dissertation import dissertation_detect


def test_pixel_liveness_known_answers() -> None:
    prev = np.zeros((2, 4), dtype=np.uint8)
    cur = np.array([[0, 10, 20, 30], [0, 0, 0, 0]], dtype=np.uint8)
    rows, cols = np.zeros(4, dtype=np.int32), np.arange(4, dtype=np.int32)
    # change 0, 10, 20, 30: median 15, deviations 15, 5, 5, 15 -> mean 10
    assert pixel_liveness(rows, cols, cur, prev) == pytest.approx(10.0)
    # a uniform change (the display's gain moving every level alike) is no liveness at all
    assert pixel_liveness(rows, cols, cur, cur + np.uint8(7)) == 0.0
    # a fall in level counts like a rise (int16 maths, no uint8 wrap-around)
    assert pixel_liveness(rows, cols, prev, cur) == pytest.approx(10.0)
    assert pixel_liveness(rows[:0], cols[:0], cur, prev) is None


def test_clusters_liveness_pools_the_pixels_and_needs_a_previous_frame(sensor: SensorConfig) -> None:
    prev = np.zeros((sensor.height, sensor.width), dtype=np.uint8)
    cur = prev.copy()
    cur[100, 100:104] = [0, 10, 20, 30]
    a = make_cluster("blue", np.full(2, 100, np.int32), np.array([100, 101], np.int32), sensor)
    b = make_cluster("blue", np.full(2, 100, np.int32), np.array([102, 103], np.int32), sensor)
    assert clusters_liveness([a, b], cur, prev) == pytest.approx(10.0)
    assert clusters_liveness([a], cur, prev) == pytest.approx(5.0)  # 0, 10: median 5
    assert clusters_liveness([a, b], cur, None) is None


def _blob(sensor: SensorConfig, cx: float, cy: float, rng: np.random.Generator | None) -> np.ndarray:
    """uint8 image: a 0.2 m (sigma) Gaussian blob at (cx, cy) m; with ``rng`` its brightness
    carries a fresh random speckle pattern (x0.4..1.6 in 0.1 m cells, coarser than the blur),
    else it is the same every frame."""
    x, y = pixel_grid_m(sensor)
    g = 230.0 * np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (2 * 0.2**2))
    if rng is not None:
        cells = rng.uniform(0.4, 1.6, (-(-g.shape[0] // 10), -(-g.shape[1] // 10)))
        g = g * np.kron(cells, np.ones((10, 10)))[: g.shape[0], : g.shape[1]]
    g[g < 40] = 0.0
    return np.clip(np.rint(g), 0, 255).astype(np.uint8)


def _params(**live: object) -> DetectParams:
    return dissertation_detect(
        {
            "preprocess": {"near_field_m": 0.0},
            "pats": {"warmup_frames": 0},
            "liveness": {"enabled": True, **live},
        }
    )


def test_a_live_red_cluster_becomes_a_red_detection_and_a_static_one_does_not(
    sensor: SensorConfig,
) -> None:
    """Two blobs sit still for 12 frames, so both turn red (score >= 5); one keeps the same
    pattern (a static reflector), the other gets a new speckle pattern every frame (a standing
    person). Only the live one is emitted, as a red detection at its position."""
    rng = np.random.default_rng(7)
    det = Detector(sensor, _params(red_detections=True, red_min_level=6.0))
    static = _blob(sensor, -1.0, 2.5, None)
    res = None
    for k in range(12):
        img = np.maximum(static, _blob(sensor, 1.0, 2.5, rng))
        res = det.step(Frame(k, 0.25 * k, img, f"f{k}"))
    assert res is not None
    assert len(res.red_clusters) == 2
    assert res.detections and all(d.band == "red" for d in res.detections)
    (live,) = res.detections
    assert live.x == pytest.approx(1.0, abs=0.05) and live.y == pytest.approx(2.5, abs=0.1)
    assert live.liveness > 6.0
    assert res.red_clusters[live.cluster_index].x == pytest.approx(1.0, abs=0.05)
    # the same frames with red detections off: nothing (both blobs are red structure)
    rng = np.random.default_rng(7)
    off = Detector(sensor, _params())
    for k in range(12):
        res = off.step(Frame(k, 0.25 * k, np.maximum(static, _blob(sensor, 1.0, 2.5, rng)), f"f{k}"))
    assert res is not None and res.detections == ()


def test_blue_detections_carry_their_liveness(sensor: SensorConfig) -> None:
    """A blob moving 0.1 m per frame is blue; its detections get a liveness from the second
    frame on (the first has no previous frame: None); without liveness.enabled it stays None."""
    rng = np.random.default_rng(3)
    on = Detector(sensor, _params())
    plain = Detector(sensor, dissertation_detect(
        {"preprocess": {"near_field_m": 0.0}, "pats": {"warmup_frames": 0}}))
    got_on, got_off = [], []
    for k in range(4):
        img = _blob(sensor, -0.5 + 0.1 * k, 2.5, rng)
        r_on = on.step(Frame(k, 0.25 * k, img, f"f{k}"))
        r_off = plain.step(Frame(k, 0.25 * k, img, f"f{k}"))
        assert len(r_on.detections) == 1 and r_on.detections[0].band == "blue"
        got_on.append(r_on.detections[0].liveness)
        got_off.append(r_off.detections[0].liveness)
    assert got_on[0] is None and all(v is not None and v > 5.0 for v in got_on[1:])
    assert all(v is None for v in got_off)


def test_red_detection_is_dropped_behind_a_nearer_walker(sensor: SensorConfig) -> None:
    """A live red cluster straight behind a (blue, moving) walker is the walker's shadow
    flickering on a static echo: with shadow_margin_m it is not emitted, with 0 it is."""
    found = {}
    for margin in (0.0, 0.3):
        rng = np.random.default_rng(11)
        det = Detector(sensor, _params(red_detections=True, red_min_level=6.0, shadow_margin_m=margin))
        res = None
        for k in range(14):
            img = _blob(sensor, 0.0, 3.5, rng)
            if k >= 10:  # a walker crossing in front, at 2 m range
                img = np.maximum(img, _blob(sensor, -0.3 + 0.15 * (k - 10), 2.0, rng))
            res = det.step(Frame(k, 0.25 * k, img, f"f{k}"))
        assert res is not None
        found[margin] = sorted(d.band for d in res.detections)
    assert found[0.0] == ["blue", "red"]
    assert found[0.3] == ["blue"]


def test_liveness_params_are_checked() -> None:
    with pytest.raises(ValidationError, match="red_detections needs liveness.enabled"):
        LivenessParams(enabled=False, red_detections=True)
    with pytest.raises(ValidationError):
        LivenessParams.model_validate({"enabled": True, "bogus": 1})
    assert LivenessParams().enabled is True  # on by default
    assert dissertation_detect().liveness.enabled is False  # off in the dissertation's pipeline


def test_no_red_detection_inside_the_site_exclusion(sensor: SensorConfig) -> None:
    """A live standing blob inside an exclusion polygon gives no red detection (the exclusion
    masks red detections as it masks blue candidates); outside it, it does."""
    found = {}
    for name, poly in (("excluded", [(0.6, 2.1), (1.4, 2.1), (1.4, 2.9), (0.6, 2.9)]),
                       ("elsewhere", [(-2.0, 1.0), (-1.5, 1.0), (-1.5, 1.5)])):
        rng = np.random.default_rng(7)
        params = dissertation_detect(
            {
                "preprocess": {"near_field_m": 0.0},
                "pats": {"warmup_frames": 0},
                "liveness": {"enabled": True, "red_detections": True, "red_min_level": 6.0},
                "exclusion": {"polygons_m": [poly]},
            }
        )
        det = Detector(sensor, params)
        res = None
        for k in range(12):
            res = det.step(Frame(k, 0.25 * k, _blob(sensor, 1.0, 2.5, rng), f"f{k}"))
        assert res is not None and len(res.red_clusters) == 1
        found[name] = [d.band for d in res.detections]
    assert found == {"excluded": [], "elsewhere": ["red"]}
