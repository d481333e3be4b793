"""Density-peak splitting of merged candidate clusters: known answers on hand-made images."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from pipeline.config import SensorConfig
from pipeline.detect.clusters import make_cluster
from pipeline.detect.params import SplitParams
from pipeline.detect.split import split_cluster, split_clusters
from pipeline.detect.step import Detector
from pipeline.frames import Frame
from pipeline.geometry import pixel_grid_m
from tests.detect.dissertation import dissertation_detect

ON = SplitParams(enabled=True)


def _blobs(sensor: SensorConfig, centres: list[tuple[float, float]], sigma: float = 0.12,
           peak: float = 250.0, floor: float = 40.0, add: bool = False) -> np.ndarray:
    """uint8 image: the max (or with ``add`` the sum, clipped at 255) of isotropic Gaussians
    (sigma m, height ``peak``) at ``centres``, zero below ``floor``."""
    x, y = pixel_grid_m(sensor)
    img = np.zeros(x.shape)
    for cx, cy in centres:
        g = peak * np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (2 * sigma**2))
        img = img + g if add else np.maximum(img, g)
    img = np.minimum(img, 255.0)
    img[img < floor] = 0.0
    return np.rint(img).astype(np.uint8)


def _cluster_of(img: np.ndarray, sensor: SensorConfig):  # type: ignore[no-untyped-def]
    rows, cols = np.nonzero(img)
    return make_cluster("blue", rows.astype(np.int32), cols.astype(np.int32), sensor)


def test_two_people_in_one_cluster_are_split_at_their_peaks(sensor: SensorConfig) -> None:
    # two Gaussians 0.5 m apart: one connected cluster (the tails touch), two peaks with a dip
    img = _blobs(sensor, [(-0.25, 2.0), (0.25, 2.0)])
    cl = _cluster_of(img, sensor)
    parts = split_cluster(cl, img, sensor, ON)
    assert len(parts) == 2
    xs = sorted(p.x for p in parts)
    assert xs[0] == pytest.approx(-0.25, abs=0.03) and xs[1] == pytest.approx(0.25, abs=0.03)
    assert all(p.y == pytest.approx(2.0, abs=0.01) for p in parts)
    # the parts partition the cluster's pixels
    assert sum(p.n_points for p in parts) == cl.n_points
    flat = np.concatenate([p.rows.astype(np.int64) * sensor.width + p.cols for p in parts])
    assert np.unique(flat).size == cl.n_points


def test_one_peak_is_not_split(sensor: SensorConfig) -> None:
    x, y = pixel_grid_m(sensor)
    # an elongated single echo (0.5 m x 0.15 m sigma): one peak
    img = 250.0 * np.exp(-((x / 0.5) ** 2 + ((y - 2.0) / 0.15) ** 2) / 2)
    img = np.where(img >= 40, np.rint(img), 0).astype(np.uint8)
    cl = _cluster_of(img, sensor)
    assert split_cluster(cl, img, sensor, ON) == [cl]


def test_a_shallow_saddle_or_close_peaks_stay_one_person(sensor: SensorConfig) -> None:
    # summed Gaussians 0.3 m apart (sigma 0.12): the saddle is 0.88 of the peaks (> 0.7)
    img = _blobs(sensor, [(-0.15, 2.0), (0.15, 2.0)], peak=140.0, add=True)
    cl = _cluster_of(img, sensor)
    near = SplitParams(enabled=True, min_separation_m=0.2, peak_radius_m=0.1)
    assert split_cluster(cl, img, sensor, near) == [cl]
    assert len(split_cluster(cl, img, sensor, near.model_copy(update={"saddle_ratio": 0.95}))) == 2
    # narrow peaks 0.4 m apart on a faint plateau (deep dip): split only when they are at least
    # min_separation_m apart
    img = np.maximum(_blobs(sensor, [(-0.2, 2.0), (0.2, 2.0)], sigma=0.06),
                     _blobs(sensor, [(0.0, 2.0)], sigma=0.2, peak=45.0, floor=30.0))
    cl = _cluster_of(img, sensor)
    assert split_cluster(cl, img, sensor, SplitParams(enabled=True, min_separation_m=0.5)) == [cl]
    parts = split_cluster(cl, img, sensor, SplitParams(enabled=True, min_separation_m=0.3))
    x, _ = pixel_grid_m(sensor)
    wx = sorted(float(np.average(x[p.rows, p.cols], weights=img[p.rows, p.cols])) for p in parts)
    # intensity centres (what the detection uses): one each side, symmetric, pulled a little
    # towards the middle by the plateau
    assert wx[0] == pytest.approx(-wx[1], abs=1e-9) and 0.15 < wx[1] < 0.2


def test_small_parts_are_given_back(sensor: SensorConfig) -> None:
    # a strong person and a faint small bump 0.5 m away: the bump's cell is below
    # min_part_points, so its peak is dropped and the cluster stays whole
    img = np.maximum(_blobs(sensor, [(0.0, 2.0)]), _blobs(sensor, [(0.5, 2.0)], sigma=0.05, peak=120,
                                                             floor=40))
    bridge = _blobs(sensor, [(0.25, 2.0)], sigma=0.1, peak=60, floor=40)
    img = np.maximum(img, bridge)
    cl = _cluster_of(img, sensor)
    assert len(split_cluster(cl, img, sensor, SplitParams(enabled=True, min_part_points=1))) == 2
    assert split_cluster(cl, img, sensor, SplitParams(enabled=True, min_part_points=400)) == [cl]


def test_disabled_split_is_the_identity(sensor: SensorConfig) -> None:
    img = _blobs(sensor, [(-0.25, 2.0), (0.25, 2.0)])
    cl = _cluster_of(img, sensor)
    assert split_clusters([cl], img, sensor, SplitParams(enabled=False)) == [cl]


def test_detector_gives_two_detections_with_split_on(sensor: SensorConfig) -> None:
    # two people joined by a 6 px bridge of half their brightness: one DBSCAN cluster
    img = _blobs(sensor, [(-0.3, 2.0), (0.3, 2.0)], floor=0.0)
    x, y = pixel_grid_m(sensor)
    img[(np.abs(x) < 0.3) & (np.abs(y - 2.0) < 0.03)] = 120
    base = {
        "preprocess": {"blur_sigma_px": 0.0, "near_field_m": 0.0},
        "pats": {"warmup_frames": 0},
        "consolidate": {"radius_m": 0.35},
    }
    off = Detector(sensor, dissertation_detect(base)).step(Frame(0, 0.0, img, "f0"))
    on = Detector(sensor, dissertation_detect({**base, "split": {"enabled": True}})).step(
        Frame(0, 0.0, img, "f0")
    )
    assert len(off.detections) == 1
    assert sorted(round(d.x, 1) for d in on.detections) == [-0.3, 0.3]
    assert "split" in on.timings_ms


def test_split_params_are_checked() -> None:
    with pytest.raises(ValidationError, match="peak_radius_m"):
        SplitParams(peak_radius_m=0.5, min_separation_m=0.4)
    with pytest.raises(ValidationError):
        SplitParams.model_validate({"enabled": True, "bogus": 1})
