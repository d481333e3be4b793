"""Known answers at the edges of the detection rules that have exact ones: the blue DBSCAN's
``eps_m`` (through `band_clusters`, what the detect step calls) and the blue extent test
(through the whole `detect_step`). Thresholds are read from the params model, each probed on
both sides of its edge, so a scaled or off-by-one threshold fails."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.config import SensorConfig
from pipeline.detect.params import DetectParams
from pipeline.detect.step import band_clusters, detect_step, init_detect_state
from pipeline.frames import Frame

SQUARE = 6  # px: a solid square blob; every pixel is within eps of all the others (core)


def binary_params() -> DetectParams:
    """The default params with blur, near field and warm-up off: the foreground is exactly
    the non-zero pixels of a hand-made frame, and the first frame is all blue."""
    return DetectParams.model_validate(
        {"preprocess": {"blur_sigma_px": 0.0, "near_field_m": 0.0}, "pats": {"warmup_frames": 0}}
    )


@pytest.mark.parametrize("algorithm", ["grid", "sklearn"])
def test_blue_dbscan_eps_edge(sensor: SensorConfig, algorithm: str) -> None:
    """Two solid squares whose nearest pixels are ``gap`` pixels apart: one cluster while
    gap * pixel_size <= eps_m (ties inside), two clusters one pixel further."""
    bp = DetectParams().blue.model_copy(update={"algorithm": algorithm})
    px = sensor.pixel_size
    assert SQUARE * SQUARE >= bp.min_samples
    g_in = math.floor(bp.eps_m / px + 1e-9)  # the widest gap still within eps
    g_out = g_in + 1
    assert g_out * px > bp.eps_m and g_out * px <= 1.2 * bp.eps_m  # a 20 % wider eps would join them
    shape = (sensor.height, sensor.width)
    for gap, n_clusters in ((g_in, 1), (g_out, 2)):
        m = np.zeros(shape, dtype=bool)
        r0, c0 = 150, 200
        m[r0 : r0 + SQUARE, c0 : c0 + SQUARE] = True
        c1 = c0 + SQUARE - 1 + gap
        m[r0 : r0 + SQUARE, c1 : c1 + SQUARE] = True
        flat = np.flatnonzero(m).astype(np.int64)
        clusters, _ = band_clusters(flat, shape, bp, "blue", sensor, None)
        assert len(clusters) == n_clusters, (gap, [c.n_points for c in clusters])
        assert sum(c.n_points for c in clusters) == 2 * SQUARE * SQUARE


def test_blue_extent_edge(sensor: SensorConfig) -> None:
    """Bars whose principal-axis extent is exactly ``min_extent_m`` (kept: the edge counts as
    inside), one pixel shorter and just over half of it (removed, reason ``blue_extent``)."""
    p = binary_params()
    t = p.blue.min_extent_m
    px = sensor.pixel_size
    img = np.zeros((sensor.height, sensor.width), dtype=np.uint8)
    spans = {"edge": round(t / px), "one_px_short": round(t / px) - 1, "over_half": math.ceil(0.55 * t / px)}
    cols = {}
    for k, (name, n) in enumerate(spans.items()):  # n pixel steps: extent n * px
        c0 = 60 + 180 * k  # 1.8 m apart: beyond the consolidation radius of any default
        img[150:156, c0 : c0 + n + 1] = 200
        cols[name] = c0
    _, res = detect_step(init_detect_state(sensor, p), Frame(index=0, t=0.0, image=img, name="bars"), p, sensor)
    ext = sorted(round(c.extent_m, 6) for c in res.candidates)
    assert ext == sorted(round(n * px, 6) for n in spans.values())  # the candidates are the bars
    assert [round(d.extent_m, 6) for d in res.detections] == [round(spans["edge"] * px, 6)]
    removed = sorted((round(r.cluster.extent_m, 6), r.stage) for r in res.removed)
    assert removed == sorted(
        (round(spans[n] * px, 6), "blue_extent") for n in ("one_px_short", "over_half")
    )
    assert 0.5 * t < spans["over_half"] * px < t
