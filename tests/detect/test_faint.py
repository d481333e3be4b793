"""Isolated faint echoes (`preprocess.faint_echoes`, ``preprocess.faint_*``): known answers."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import NDArray
from pydantic import ValidationError

from pipeline.config import SensorConfig
from pipeline.detect.params import PreprocessParams
from pipeline.detect.preprocess import faint_echoes
from pipeline.detect.step import Detector, make_geometry
from pipeline.frames import Frame
from pipeline.geometry import pixel_grid_m
from tests.detect.dissertation import dissertation_detect

THR = 100.0  # the threshold the strong mask is cut at in these tests


def _disc(img: NDArray[np.uint8], sensor: SensorConfig, cx: float, cy: float, r: float, v: int) -> None:
    x, y = pixel_grid_m(sensor)
    img[np.hypot(x - cx, y - cy) <= r] = v


def _run(
    img: NDArray[np.uint8],
    sensor: SensorConfig,
    ratio: float = 0.6,
    min_range_m: float = 2.0,
    min_pixels: int = 300,
    ghost_m: float = 0.8,
) -> NDArray[np.bool_]:
    geo = make_geometry(sensor, dissertation_detect())
    return faint_echoes(
        img, THR, img > THR, geo.col_x, geo.row_y, geo.range_m,
        ratio, min_range_m, min_pixels, ghost_m,
    )


def _at(mask: NDArray[np.bool_], sensor: SensorConfig, x: float, y: float) -> bool:
    col = int((x - sensor.fov_x[0]) / sensor.pixel_size)
    row = int((y - sensor.fov_y[0]) / sensor.pixel_size)
    return bool(mask[row, col])


@pytest.fixture
def scene(sensor: SensorConfig) -> NDArray[np.uint8]:
    """Blank frame with: a bright walker at (0, 1.5); a faint (70 > 0.6 x 100) 0.15 m disc far
    out at (1.0, 2.8) (~700 px); a faint one too small (0.05 m, ~80 px) at (-1.5, 2.6); a faint
    one 0.5 m straight behind the bright walker at (0, 2.0) (its floor-bounce ghost); a bright
    disc at (-2.0, 3.0) with a faint 0.1 m halo; a faint disc at range 1.7 m, (1.2, 1.2); and a
    dim (55 < 60) disc at (2.0, 2.5)."""
    img = np.zeros((sensor.height, sensor.width), dtype=np.uint8)
    _disc(img, sensor, 0.0, 1.5, 0.12, 200)
    _disc(img, sensor, 1.0, 2.8, 0.15, 70)
    _disc(img, sensor, -1.5, 2.6, 0.05, 70)
    _disc(img, sensor, 0.0, 2.0, 0.15, 70)
    _disc(img, sensor, -2.0, 3.0, 0.25, 70)
    _disc(img, sensor, -2.0, 3.0, 0.15, 200)
    _disc(img, sensor, 1.2, 1.2, 0.15, 70)
    _disc(img, sensor, 2.0, 2.5, 0.15, 55)
    return img


def test_only_isolated_large_far_faint_regions_are_added(sensor: SensorConfig, scene: NDArray[np.uint8]) -> None:
    out = _run(scene, sensor)
    assert _at(out, sensor, 1.0, 2.8)  # isolated, large, beyond 2 m
    assert not _at(out, sensor, -1.5, 2.6)  # < 300 px
    assert not _at(out, sensor, 0.0, 2.0)  # bright echo 0.5 m in front: a ghost
    assert not _at(out, sensor, -2.0, 3.0 + 0.2)  # the halo of a bright echo is not grown
    assert not _at(out, sensor, 1.2, 1.2)  # range 1.7 m < 2 m
    assert not _at(out, sensor, 2.0, 2.5)  # 55 is not above 0.6 x 100
    assert not (out & (scene > THR)).any()  # never a strong pixel
    x, y = pixel_grid_m(sensor)
    far = np.hypot(x - 1.0, y - 2.8) <= 0.15
    assert np.array_equal(out, far)  # exactly that disc


def test_each_rule_can_be_relaxed(sensor: SensorConfig, scene: NDArray[np.uint8]) -> None:
    assert _at(_run(scene, sensor, min_pixels=50), sensor, -1.5, 2.6)
    assert _at(_run(scene, sensor, ghost_m=0.0), sensor, 0.0, 2.0)
    # the ghost rule looks only ghost_m deep: the bright walker is 0.5 - 0.12 - 0.15 = 0.23 m
    # in front of the faint disc's nearest pixel
    assert not _at(_run(scene, sensor, ghost_m=0.3), sensor, 0.0, 2.0)
    assert _at(_run(scene, sensor, ghost_m=0.2), sensor, 0.0, 2.0)
    assert _at(_run(scene, sensor, min_range_m=1.5), sensor, 1.2, 1.2)
    assert _at(_run(scene, sensor, ratio=0.5), sensor, 2.0, 2.5)
    assert not _run(scene, sensor, ratio=0.0).any()


def test_a_faint_region_beside_a_bright_echo_is_not_a_ghost(sensor: SensorConfig) -> None:
    img = np.zeros((sensor.height, sensor.width), dtype=np.uint8)
    _disc(img, sensor, 0.0, 1.5, 0.12, 200)
    # 0.5 m further but 20 deg to the side: outside the bright echo's bearing
    r, a = np.hypot(0.0, 2.0), np.radians(20.0)
    _disc(img, sensor, r * np.sin(a), r * np.cos(a), 0.15, 70)
    assert _at(_run(img, sensor, min_range_m=1.5), sensor, r * np.sin(a), r * np.cos(a))


def test_ghost_rule_looks_in_front_only_and_across_bearing_zero(sensor: SensorConfig) -> None:
    # a bright echo 0.3 m *behind* a faint region does not veto it
    img = np.zeros((sensor.height, sensor.width), dtype=np.uint8)
    _disc(img, sensor, 1.0, 2.4, 0.12, 70)
    _disc(img, sensor, 1.0 * 2.7 / 2.4 + 0.0, 2.7, 0.05, 200)
    assert _at(_run(img, sensor, min_pixels=50), sensor, 1.0, 2.4)
    # a wide faint arc across bearing 0 with a bright spot straight ahead 0.3 m in front of its
    # nearest point: the part of the sector at bearing 0 is the farthest from the corners
    img = np.zeros((sensor.height, sensor.width), dtype=np.uint8)
    x, y = pixel_grid_m(sensor)
    r, az = np.hypot(x, y), np.arctan2(x, y)
    img[(r >= 3.0) & (r <= 3.1) & (np.abs(az) <= np.radians(40))] = 70
    img[np.hypot(x, y - 2.72) <= 0.02] = 200
    assert not _at(_run(img, sensor), sensor, 0.0, 3.05)
    img[np.hypot(x, y - 2.72) <= 0.02] = 0
    assert _at(_run(img, sensor), sensor, 0.0, 3.05)


def test_a_view_beside_the_sensor_is_searched_whole() -> None:
    side = SensorConfig(fov_y=(-1.0, 2.5))  # y <= 0: bearings beyond +-90 deg
    img = np.zeros((side.height, side.width), dtype=np.uint8)
    x, y = pixel_grid_m(side)
    r, az = np.hypot(x, y), np.arctan2(x, y)
    arc = (r >= 2.0) & (r <= 2.1) & (az >= np.radians(50)) & (az <= np.radians(130))
    img[arc] = 70
    img[np.hypot(x - 1.95, y - 0.0) <= 0.03] = 200  # 1.95 m out at bearing 90 deg: in front
    geo = make_geometry(side, dissertation_detect())
    out = faint_echoes(img, THR, img > THR, geo.col_x, geo.row_y, geo.range_m, 0.6, 1.0, 50, 0.8)
    assert not out[arc].any()


def test_only_the_part_beyond_the_minimum_range_counts(sensor: SensorConfig) -> None:
    img = np.zeros((sensor.height, sensor.width), dtype=np.uint8)
    _disc(img, sensor, 0.0, 2.0, 0.2, 70)  # range 1.8 .. 2.2 m
    out = _run(img, sensor)
    x, y = pixel_grid_m(sensor)
    assert np.array_equal(out, (np.hypot(x, y - 2.0) <= 0.2) & (np.hypot(x, y) >= 2.0))


def test_params_are_checked() -> None:
    assert PreprocessParams().faint_ratio == 0.6  # on by default
    assert dissertation_detect().preprocess.faint_ratio == 0.0  # the dissertation: Otsu only
    with pytest.raises(ValidationError, match="faint_ratio"):
        PreprocessParams(faint_ratio=0.96)
    with pytest.raises(ValidationError, match="faint_min_pixels"):
        PreprocessParams(faint_min_pixels=0)


def test_detector_foreground_gains_the_faint_echo_only_when_asked(sensor: SensorConfig) -> None:
    img = np.zeros((sensor.height, sensor.width), dtype=np.uint8)
    _disc(img, sensor, 0.0, 1.6, 0.3, 250)  # a large bright return sets Otsu high
    _disc(img, sensor, 1.5, 3.0, 0.3, 50)  # a far, fainter one
    frame = Frame(index=0, t=0.0, image=img)
    off = Detector(sensor, dissertation_detect()).step(frame)
    on = Detector(sensor, dissertation_detect({"preprocess": {"faint_ratio": 0.3}})).step(frame)
    # Otsu alone leaves the far echo out (its blurred level is below the threshold) ...
    assert off.otsu_threshold == on.otsu_threshold
    far = np.zeros(off.blurred.shape, dtype=bool)
    _disc(far.view(np.uint8), sensor, 1.5, 3.0, 0.02, 1)
    assert off.blurred[far].max() <= off.otsu_threshold
    assert not _at(off.foreground, sensor, 1.5, 3.0)
    # ... and the faint rule brings it in, in the Otsu mask and the foreground layers alike
    assert _at(on.foreground, sensor, 1.5, 3.0) and _at(on.otsu_mask, sensor, 1.5, 3.0)
    assert _at(on.foreground, sensor, 0.0, 1.6) and _at(off.foreground, sensor, 0.0, 1.6)
    assert np.array_equal(on.foreground & ~off.foreground, on.otsu_mask & ~off.otsu_mask)
