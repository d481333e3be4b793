"""Every bundled scene renders frames that look like the real ones: over a short session, the
median non-zero pixel share and the median non-zero value fall in the three real frames' range
(0.067-0.107, 35-45; pipeline/sim/calibration.py). Scenes that do not yet are marked as known
gaps (strict: the mark must go when they do)."""

from __future__ import annotations

import pytest

from pipeline.sim.calibration import REAL_P50_RANGE, REAL_SHARE_RANGE, render_look
from pipeline.sim.scenes import scene_names

# measured with this test's render (docs/simulator.md, "Look of the scenes"): darker or dimmer
# than the real frames
KNOWN_GAPS: dict[str, str] = {
    "corridor": "non-zero share 0.056 (< 0.067): little static structure, walkers set the frame maximum",
    "crowd": "non-zero share 0.058, median value 30.5: near walkers set the frame maximum",
    "ucy_zara": "non-zero share 0.065 (< 0.067), median value 56.5 (> 45)",
}


@pytest.mark.parametrize(
    "scene",
    [pytest.param(s, marks=pytest.mark.xfail(strict=True, reason=KNOWN_GAPS[s])) if s in KNOWN_GAPS else s for s in scene_names()],
)
def test_a_short_render_looks_like_the_real_frames(scene: str) -> None:
    lk = render_look(scene, seconds=20.0, seed=777, every=2)
    assert REAL_SHARE_RANGE[0] <= lk["share_median"] <= REAL_SHARE_RANGE[1], f"share {lk['share_median']:.3f}"
    assert REAL_P50_RANGE[0] <= lk["p50_median"] <= REAL_P50_RANGE[1], f"median value {lk['p50_median']:.1f}"
