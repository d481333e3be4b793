"""Trajectory datasets from the social-force walkers (the default of ``simulate-trajectories``).

People arrive through doors spread round the area's boundary (just outside it), visit 0-2 of a
few places drawn inside the area for each run (half of them stops with a pause, half points
walked past), and leave through another door; the motion is `pipeline.sim.walkers` (smooth
turns and speed changes, slowing before stops, avoiding each other). Each person's samples at
``rate_hz`` from entering the area until first leaving it become one `Trajectory`, in the same
format as the dissertation's random-walk simulator (`pipeline.sim.trajectories`, kept as the
``dissertation`` model). All randomness comes from the generator passed in.
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from pipeline.sim.flows import Door, Flow, Place, flow_plans
from pipeline.sim.trajectories import Trajectory
from pipeline.sim.walkers import WalkerModel, simulate_walkers


class SocialTrajectoryParams(BaseModel):
    """Parameters of the social-force trajectory dataset (defaults: the bundled scenes' walkers)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    x_range: tuple[float, float] = (-3.0, 3.0)
    y_range: tuple[float, float] = (0.1, 3.6)
    rate_hz: float = Field(default=4.0, gt=0.0)
    arrival_s: tuple[float, float] = (2.0, 8.0)
    max_people: int = Field(default=6, ge=1, le=40)
    speed: tuple[float, float] = Field(default=(1.05, 0.2), description="desired speed mean, sd (m/s)")
    speed_clip: tuple[float, float] = (0.4, 1.8)
    doors: int = Field(default=12, ge=2, le=100, description="doors evenly round the boundary")
    places: int = Field(default=6, ge=0, le=50, description="places drawn inside the area per run")
    stop_share: float = Field(default=0.5, ge=0.0, le=1.0, description="share of the places that are stops")
    pause_s: tuple[float, float] = (1.0, 15.0)
    visits: tuple[int, int] = (0, 2)
    walker_model: WalkerModel = Field(default_factory=WalkerModel)

    @model_validator(mode="after")
    def _check(self) -> SocialTrajectoryParams:
        for name in ("x_range", "y_range", "arrival_s", "speed_clip", "pause_s", "visits"):
            lo, hi = getattr(self, name)
            if not lo <= hi:
                raise ValueError(f"{name}: min {lo} must not exceed max {hi}")
        if self.x_range[0] == self.x_range[1] or self.y_range[0] == self.y_range[1]:
            raise ValueError("x_range/y_range: the area must have a non-zero size")
        if self.arrival_s[0] <= 0:
            raise ValueError("arrival_s: must be positive")
        return self


def _doors(prm: SocialTrajectoryParams) -> list[Door]:
    (x0, x1), (y0, y1) = prm.x_range, prm.y_range
    w, h = x1 - x0, y1 - y0
    per = 2 * (w + h)
    out = []
    for i in range(prm.doors):
        s = (i + 0.5) * per / prm.doors
        if s < w:
            p = (x0 + s, y0 - 0.3)
        elif s < w + h:
            p = (x1 + 0.3, y0 + s - w)
        elif s < 2 * w + h:
            p = (x1 - (s - w - h), y1 + 0.3)
        else:
            p = (x0 - 0.3, y1 - (s - 2 * w - h))
        out.append(Door(name=f"door{i}", at=p, spread_m=0.25 * per / prm.doors))
    return out


def simulate_social(prm: SocialTrajectoryParams, duration_s: float, rng: np.random.Generator) -> list[Trajectory]:
    """Trajectories of ``duration_s`` seconds of arrivals (entry order = id order)."""
    (x0, x1), (y0, y1) = prm.x_range, prm.y_range
    places = []
    for i in range(prm.places):
        at = (float(rng.uniform(x0 + 0.4, x1 - 0.4)), float(rng.uniform(y0 + 0.4, y1 - 0.4)))
        stop = bool(rng.uniform() < prm.stop_share)
        places.append(Place(name=f"place{i}", kind="stop" if stop else "pass", at=at, radius_m=0.3, pause_s=prm.pause_s))
    flow = Flow(
        doors=_doors(prm), places=places, arrival_s=prm.arrival_s, max_people=prm.max_people,
        visits=prm.visits, speed=prm.speed, speed_clip=prm.speed_clip, same_door_prob=0.0,
    )
    plans = flow_plans(flow, duration_s, rng)
    res = simulate_walkers(plans, duration_s, prm.walker_model, rng)
    dt = 1.0 / prm.rate_hz
    out: list[Trajectory] = []
    for t, xy in res:
        if t[0] >= duration_s:
            continue
        k0 = math.ceil(t[0] / dt - 1e-9)
        k1 = math.floor(min(t[-1], duration_s - 1e-9) / dt + 1e-9)
        if k1 <= k0:
            continue
        tt = dt * np.arange(k0, k1 + 1)
        q = np.stack([np.interp(tt, t, xy[:, 0]), np.interp(tt, t, xy[:, 1])], axis=1)
        inside = (q[:, 0] >= x0) & (q[:, 0] <= x1) & (q[:, 1] >= y0) & (q[:, 1] <= y1)
        if not inside.any():
            continue
        a = int(np.argmax(inside))
        rest = np.flatnonzero(~inside[a:])
        b = a + int(rest[0]) if rest.size else inside.size
        if b - a < 2:
            continue
        p = q[a:b]
        v = np.zeros_like(p)
        v[:-1] = np.diff(p, axis=0) / dt
        v[-1] = v[-2]
        paused = np.hypot(v[:, 0], v[:, 1]) < 0.05
        out.append(Trajectory(len(out) + 1, k0 + a, p, v, paused))
    return out
