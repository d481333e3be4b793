"""The walkers of the realistic scenes move like the real UCY pedestrians (docs/simulator.md,
"Walker model"): measured like with like (4 Hz, cut to the sensor's field of view), the
simulated +1 s constant-velocity hit rate and median speed sit inside the range spanned by the
two real recordings, widened by 5 points and 0.1 m/s."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.sim import motion_stats as ms
from pipeline.sim.realmotion import Track


@pytest.fixture(scope="module")
def real() -> list[dict[str, float]]:
    # a coarser window grid than the documented table (4 m, no rotation): the same figures
    # to within a point, in a second
    return [ms.motion_stats(ms.real_pieces(ms.UCY_DIR / f, grid_m=4.0, rotations=(0.0,))) for f in ms.REAL_FILES]


@pytest.fixture(scope="module")
def sim() -> dict[str, float]:
    pieces: list[Track] = []
    for scene in ("lab", "corridor", "stop_and_go"):
        pieces.extend(ms.scene_pieces(scene, [1, 2], 90.0))
    return ms.motion_stats(pieces)


def test_real_recordings_give_the_documented_figures(real: list[dict[str, float]]) -> None:
    zara, students = real
    assert zara["speed_p50"] == pytest.approx(1.12, abs=0.03)
    assert students["speed_p50"] == pytest.approx(0.52, abs=0.03)
    assert 0.93 <= zara["cv1s_hit"] <= 0.97 and 0.94 <= students["cv1s_hit"] <= 0.98


def test_simulated_cv_hit_rate_and_speed_median_sit_in_the_real_range(real: list[dict[str, float]], sim: dict[str, float]) -> None:
    hits = [r["cv1s_hit"] for r in real]
    speeds = [r["speed_p50"] for r in real]
    assert min(hits) - 0.05 <= sim["cv1s_hit"] <= max(hits) + 0.05, f"CV 1 s hit {sim['cv1s_hit']:.3f} vs real {hits}"
    assert min(speeds) - 0.1 <= sim["speed_p50"] <= max(speeds) + 0.1, f"speed p50 {sim['speed_p50']:.2f} vs real {speeds}"
    # smooth motion: accelerations bounded like walking people's (real p99 ~1.25 m/s^2 at 4 Hz)
    assert sim["accel_p99"] <= 1.3
    assert sim["stops"] > 0 and 0.1 <= sim["stopped_share"] <= 0.45


def test_the_old_instant_turn_walkers_would_fail_the_same_check(real: list[dict[str, float]]) -> None:
    """The check can fail: the piecewise-linear paths of simulator 1.3 (motion = schedule)
    are far from the real range (issue 21: ~50 % hits even from the true velocity)."""
    from pipeline.sim.scenes import Scene, Walker, build_paths

    walkers = [Walker(waypoints=[(0.0, 2.0)], random_duration_s=80.0, area=(-1.5, 1.5, 1.2, 3.2), speed=1.1, random_pause_prob=0.15) for _ in range(3)]
    sc = Scene(name="old", walkers=walkers, motion="schedule", min_separation_m=0.5)
    paths = build_paths(sc, 90.0, np.random.default_rng(1))
    old = ms.motion_stats(ms.sim_pieces([(p.t, p.xy) for p in paths]))
    assert old["cv1s_hit"] < min(r["cv1s_hit"] for r in real) - 0.15
