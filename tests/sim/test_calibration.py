"""Rendered lab frames have the summary statistics of the real frames (within stated tolerances)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from pipeline.config import SensorConfig
from pipeline.sim.calibration import frame_stats, mean_stats
from pipeline.sim.scenes import load_scene
from pipeline.sim.session import SceneSimulator
from tests.conftest import real_frame_paths

# statistic -> allowed absolute difference between the rendered mean and the real mean
TOLERANCE: dict[str, float] = {
    "nonzero_share": 0.03,
    "p10": 6.0,
    "p25": 8.0,
    "p50": 15.0,
    "p75": 25.0,
    "p90": 30.0,
    "arc_width_median_deg": 5.0,
    "arc_width_p90_deg": 10.0,
}


@pytest.fixture(scope="module")
def rendered() -> dict[str, float]:
    sensor = SensorConfig()
    sim = SceneSimulator(load_scene("lab"), sensor, 120.0, np.random.default_rng(1))
    frames = [sim.render(i, 5.0 * i).image for i in range(24)]
    return mean_stats(frames, sensor)


@pytest.fixture(scope="module")
def real() -> dict[str, float]:
    sensor = SensorConfig()
    frames = [cv2.imread(str(p), cv2.IMREAD_GRAYSCALE) for p in real_frame_paths()]
    return mean_stats(frames, sensor)


def test_real_frames_have_the_documented_statistics(real: dict[str, float]) -> None:
    assert 0.07 <= real["nonzero_share"] <= 0.11
    assert real["p50"] == pytest.approx(40.7, abs=1.0)
    assert real["arc_width_median_deg"] == pytest.approx(9.6, abs=0.5)


@pytest.mark.parametrize("stat", sorted(TOLERANCE))
def test_rendered_lab_frames_match_real_statistics(stat: str, rendered: dict[str, float], real: dict[str, float]) -> None:
    assert abs(rendered[stat] - real[stat]) <= TOLERANCE[stat], (
        f"{stat}: rendered {rendered[stat]:.3f} vs real {real[stat]:.3f} (tolerance {TOLERANCE[stat]})"
    )


# the rendered statistics themselves (deterministic: scene lab, seed 1; docs/simulator.md
# section 3): a regression check, so a renderer change that moves them is seen and re-documented
RENDERED: dict[str, tuple[float, float]] = {
    "nonzero_share": (0.073, 0.002),
    "p10": (2.88, 0.5),
    "p25": (10.98, 0.5),
    "p50": (37.04, 0.5),
    "p75": (83.50, 0.5),
    "p90": (131.37, 0.5),
    "arc_width_median_deg": (11.47, 0.3),
    "arc_width_p90_deg": (26.37, 0.3),
}


@pytest.mark.parametrize("stat", sorted(RENDERED))
def test_rendered_lab_statistics_are_the_documented_ones(stat: str, rendered: dict[str, float]) -> None:
    want, tol = RENDERED[stat]
    assert rendered[stat] == pytest.approx(want, abs=tol), f"{stat}: rendered {rendered[stat]:.3f}"


def test_each_rendered_frame_is_mostly_black() -> None:
    sensor = SensorConfig()
    sim = SceneSimulator(load_scene("lab"), sensor, 30.0, np.random.default_rng(2))
    for i in range(0, 100, 25):
        s = frame_stats(sim.render(i, i * 0.25).image, sensor)
        assert 0.02 <= s["nonzero_share"] <= 0.18
