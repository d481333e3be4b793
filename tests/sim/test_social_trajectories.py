"""simulate-trajectories' default model: social-force walkers in the dataset format."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline.cli import main
from pipeline.sim.social_trajectories import SocialTrajectoryParams, simulate_social

PRM = SocialTrajectoryParams()


def test_rows_follow_their_velocities_inside_the_area_with_smooth_motion() -> None:
    trajs = simulate_social(PRM, 120.0, np.random.default_rng(4))
    assert len(trajs) >= 10 and [t.id for t in trajs] == list(range(1, len(trajs) + 1))
    for tr in trajs:
        assert np.allclose(tr.xy[1:], tr.xy[:-1] + tr.v[:-1] * 0.25, atol=1e-9)
        assert np.all((tr.xy[:, 0] >= -3.0) & (tr.xy[:, 0] <= 3.0) & (tr.xy[:, 1] >= 0.1) & (tr.xy[:, 1] <= 3.6))
        if len(tr.xy) > 2:  # 4 Hz differences of a motion bounded at 0.8 m/s^2
            assert np.hypot(*np.diff(tr.v[:-1], axis=0).T).max() / 0.25 <= 0.8 + 1e-6
        assert np.array_equal(tr.paused, np.hypot(*tr.v.T) < 0.05)
    assert any(tr.paused.any() for tr in trajs)  # some stop at a place


def test_command_defaults_to_the_social_model_and_keeps_the_dissertation_one(tmp_path: Path) -> None:
    a, b, c = tmp_path / "a.csv", tmp_path / "b.csv", tmp_path / "c.csv"
    assert main(["simulate-trajectories", "--minutes", "1", "--seed", "3", "--out", str(a)]) == 0
    assert main(["simulate-trajectories", "--minutes", "1", "--seed", "3", "--model", "social", "--out", str(b)]) == 0
    assert main(["simulate-trajectories", "--minutes", "1", "--seed", "3", "--model", "dissertation", "--out", str(c)]) == 0
    assert a.read_text() == b.read_text() != c.read_text()
    assert a.read_text().splitlines()[0] == "t,id,x,y,vx,vy,x_025s,y_025s,x_1s,y_1s"
    bad = tmp_path / "p.json"
    bad.write_text('{"arrival_s": [5, 1]}')
    assert main(["simulate-trajectories", "--minutes", "1", "--params", str(bad), "--out", str(tmp_path / "d.csv")]) == 2
