"""Point-spread functions, CFAR, geometry helpers and the imaging of single reflectors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.config import SensorConfig
from pipeline.geometry import m_to_px_index
from pipeline.sim.physics import (
    PhysicsParams,
    absorption,
    array_factor,
    azimuth_psf,
    range_psf,
    spreading,
)
from pipeline.sim.render import Renderer, cfar_mask
from pipeline.sim.scenes import Face, Reflector, Scene, Walker
from pipeline.sim.session import (
    SceneSimulator,
    blocked_by_circles,
    blocked_by_segments,
    mirror_point,
)

PRM = PhysicsParams()


def test_array_factor_peak_nulls_and_first_side_lobe() -> None:
    n, d = 8, 0.5
    assert array_factor(np.array([0.0]), n, d)[0] == pytest.approx(1.0)
    # first null at du = lambda / (N d)
    assert abs(array_factor(np.array([1.0 / (n * d)]), n, d)[0]) < 1e-9
    du = np.linspace(1.0 / (n * d), 2.0 / (n * d), 2001)
    side = np.abs(array_factor(du, n, d)).max()
    assert 20 * math.log10(side) == pytest.approx(-12.8, abs=0.5)  # -13 dB one way


def test_azimuth_psf_widens_as_one_over_cos_theta() -> None:
    grid = np.linspace(-1.57, 1.57, 3001)
    widths = []
    for th0 in (0.0, math.radians(50.0)):
        p = np.abs(azimuth_psf(grid, np.array([th0]), PRM)[0])
        above = grid[p >= 0.5 * p.max()]
        widths.append(above.max() - above.min())
    assert widths[1] / widths[0] == pytest.approx(1.0 / math.cos(math.radians(50.0)), rel=0.08)


def test_range_psf_peak_at_echo_and_ringdown_behind() -> None:
    r = np.arange(1.0, 3.0, 0.001)
    p = range_psf(r, np.array([2.0]), PRM)[:, 0]
    # the envelope rises at the echo and peaks just behind it (attack + first ring-down lobe)
    assert 2.0 <= r[np.argmax(p)] <= 2.03
    assert p[np.argmin(np.abs(r - 2.0))] == pytest.approx(1.0, abs=1e-6)
    before = p[(r > 1.8) & (r < 1.85)].max()
    behind = p[(r > 2.15) & (r < 2.2)].max()
    assert behind > 10 * before  # ring-down only behind the echo


def test_spreading_and_absorption_known_values() -> None:
    assert spreading(np.array([2.0]), 2.0)[0] == pytest.approx(0.25)
    assert spreading(np.array([4.0]), 1.5)[0] == pytest.approx(0.125)
    # 1.3 dB/m over 2 x 2 m = 5.2 dB
    assert 20 * math.log10(absorption(np.array([2.0]), PRM)[0]) == pytest.approx(-5.2)


def test_lookup_psfs_match_the_exact_functions() -> None:
    ren = Renderer(SensorConfig(), PRM)
    r0 = np.array([1.234, 2.5, 3.9])
    th0 = np.array([-0.7, 0.0, 0.4])
    rp, ap = ren.psfs(r0, th0)
    np.testing.assert_allclose(rp, range_psf(ren.grid.r, r0, PRM), atol=0.02)
    np.testing.assert_allclose(ap, azimuth_psf(ren.grid.theta, th0, PRM), atol=0.01)


def test_cfar_keeps_a_peak_and_drops_a_flat_floor() -> None:
    p = np.ones((200, 3), np.float32)
    p[100, :] = 50.0
    keep = cfar_mask(p, guard=3, train=10, ratio=1.0)
    assert keep[100].all()
    assert not keep[:90].any() and not keep[111:].any()


def test_geometry_helpers_known_answers() -> None:
    wall = Face(p0=(2.0, -1.0), p1=(2.0, 5.0))
    assert mirror_point(1.0, 1.0, wall) == pytest.approx((3.0, 1.0))
    assert mirror_point(3.0, 1.0, wall) is None  # behind the wall
    px, py = np.array([0.0, 1.0]), np.array([3.0, 3.0])
    own = np.array([0, 0])
    blocked = blocked_by_circles(px, py, own, np.array([0.0]), np.array([1.5]), np.array([0.2]), np.array([9]))
    assert blocked.tolist() == [True, False]
    seg = np.array([[-0.5, 2.0, 0.5, 2.0]])
    assert blocked_by_segments(px, py, own, seg, np.array([7])).tolist() == [True, False]


def _single(at: tuple[float, float]) -> np.ndarray:
    scene = Scene(name="one", reflectors=[Reflector(at=at, strength=1.0, shape="point", height=0.595)], physics=PhysicsParams(splash_level=0.0))
    sim = SceneSimulator(scene, SensorConfig(), 1.0, np.random.default_rng(0))
    return sim.render(0, 0.0).image


def test_point_reflector_images_as_an_arc_at_its_range() -> None:
    sensor = SensorConfig()
    img = _single((0.0, 2.5))
    rows, cols = np.nonzero(img)
    assert rows.size > 100
    ys = sensor.fov_y[0] + (rows + 0.5) * sensor.pixel_size
    xs = sensor.fov_x[0] + (cols + 0.5) * sensor.pixel_size
    r = np.hypot(xs, ys)
    w = img[rows, cols].astype(float)
    assert np.average(r, weights=w) == pytest.approx(2.5, abs=0.08)
    th = np.degrees(np.arctan2(xs, ys))
    assert np.average(th, weights=w) == pytest.approx(0.0, abs=1.5)
    assert th.max() - th.min() > 8.0  # an arc, not a dot
    row, col = m_to_px_index(0.0, 2.5, sensor)
    assert img[int(row) - 15 : int(row) + 15, int(col) - 3 : int(col) + 3].max() > 200


def test_a_walker_behind_another_is_shadowed_and_out_of_fov_is_invisible() -> None:
    walkers = [
        Walker(waypoints=[(0.0, 1.6)], pauses=[{"at": 0, "seconds": 10.0}]),
        Walker(waypoints=[(0.0, 3.0)], pauses=[{"at": 0, "seconds": 10.0}]),
        Walker(waypoints=[(0.0, 0.5)], pauses=[{"at": 0, "seconds": 10.0}]),
    ]
    scene = Scene(name="shadow", walkers=walkers, motion="schedule")
    sim = SceneSimulator(scene, SensorConfig(), 5.0, np.random.default_rng(1))
    fr = sim.render(0, 1.0)
    vis = {g.id: g.visible for g in fr.truth}
    assert vis[1] is True
    assert vis[3] is False  # inside r < 0.8 m nothing is imaged
    counts = np.bincount(fr.labels.ravel(), minlength=256)
    assert counts[10 + 2] < counts[10 + 1] / 5  # the far one is in the near one's shadow
