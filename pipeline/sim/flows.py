"""People arriving, visiting places and leaving: the ``flow`` block of a scene.

A flow has doors (entries and exits at or beyond the edge of the field of view), places
(a desk where people stop, a point people walk past, a queue) and an arrival process. Every
arrival draws an entry door, 0..n places to visit and an exit door, and becomes a walker
`Plan` (see `pipeline.sim.walkers`). All draws come from the generator passed in.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from pipeline.sim.walkers import Goal, Plan

Point = tuple[float, float]


class Door(BaseModel):
    """An entry/exit: people appear and disappear within ``spread_m`` of ``at`` (along x or y,
    whichever edge the door sits on: the spread is isotropic)."""

    model_config = ConfigDict(extra="forbid")

    name: str = "door"
    at: Point
    spread_m: float = Field(default=0.3, ge=0.0)
    weight: float = Field(default=1.0, ge=0.0)
    entry: bool = True
    exit: bool = True


class Place(BaseModel):
    """A place people go to: ``stop`` (stand ``pause_s`` within ``radius_m`` of ``at``: a desk,
    a shelf), ``pass`` (walk past it: round furniture, across a hall) or ``queue`` (stand in
    line from ``at`` backwards by ``queue_step`` per person; the one at the head is served
    for ``pause_s``)."""

    model_config = ConfigDict(extra="forbid")

    name: str = "place"
    kind: Literal["stop", "pass", "queue"] = "stop"
    at: Point
    radius_m: float = Field(default=0.3, ge=0.0)
    pause_s: tuple[float, float] = (2.0, 10.0)
    queue_step: Point = (0.0, 0.6)
    weight: float = Field(default=1.0, ge=0.0, description="relative chance of being chosen among the places")
    share: float = Field(default=1.0, ge=0.0, le=1.0, description="chance that a visit chosen here really happens")

    @model_validator(mode="after")
    def _check(self) -> Place:
        if self.pause_s[0] > self.pause_s[1] or self.pause_s[0] < 0:
            raise ValueError(f"pause_s: expected 0 <= min <= max, got {self.pause_s}")
        return self


class Flow(BaseModel):
    """Arrivals: one every U(``arrival_s``) s from ``first_s``, at most ``max_people`` present
    (estimated from each plan's length; an arrival that would exceed it is skipped), visiting
    U{``visits``} distinct places, at a desired speed N(``speed``) clipped to ``speed_clip``."""

    model_config = ConfigDict(extra="forbid")

    doors: list[Door] = Field(min_length=1)
    places: list[Place] = Field(default_factory=list)
    first_s: float = Field(default=0.0, ge=0.0)
    arrival_s: tuple[float, float] = (4.0, 12.0)
    max_people: int = Field(default=4, ge=1, le=40)
    visits: tuple[int, int] = (0, 2)
    speed: tuple[float, float] = Field(default=(1.1, 0.18), description="mean, sd (m/s)")
    speed_clip: tuple[float, float] = (0.5, 1.8)
    same_door_prob: float = Field(default=0.2, ge=0.0, le=1.0, description="leave by the entry door")
    initial_people: int = Field(default=0, ge=0, le=40, description="people already in view at t = 0")
    initial_area: tuple[float, float, float, float] = Field(
        default=(-2.5, 2.5, 0.9, 3.2), description="x0, x1, y0, y1 (m) where the initial people stand"
    )

    @model_validator(mode="after")
    def _check(self) -> Flow:
        if not 0 < self.arrival_s[0] <= self.arrival_s[1]:
            raise ValueError(f"arrival_s: expected 0 < min <= max, got {self.arrival_s}")
        if not 0 <= self.visits[0] <= self.visits[1]:
            raise ValueError(f"visits: expected 0 <= min <= max, got {self.visits}")
        if not any(d.entry for d in self.doors) or not any(d.exit for d in self.doors):
            raise ValueError("doors: need at least one entry and one exit")
        return self


def _pick(rng: np.random.Generator, weights: list[float]) -> int:
    w = np.asarray(weights, dtype=np.float64)
    if w.sum() <= 0:
        w = np.ones_like(w)
    return int(rng.choice(w.size, p=w / w.sum()))


def _jitter(at: Point, r: float, rng: np.random.Generator) -> tuple[float, float]:
    if r <= 0:
        return float(at[0]), float(at[1])
    a = rng.uniform(0, 2 * math.pi)
    d = r * math.sqrt(rng.uniform())
    return float(at[0] + d * math.cos(a)), float(at[1] + d * math.sin(a))


def flow_plans(flow: Flow, end_s: float, rng: np.random.Generator, queue_base: int = 0) -> list[Plan]:
    """The plans of all arrivals before ``end_s`` (time order). Queue places get indices
    ``queue_base + place index``."""
    plans: list[Plan] = []
    busy: list[tuple[float, float]] = []  # estimated (start, end) of each plan
    entries = [i for i, d in enumerate(flow.doors) if d.entry]
    exits = [i for i, d in enumerate(flow.doors) if d.exit]
    placed: list[tuple[float, float]] = []
    for _ in range(flow.initial_people):  # already inside, at least 0.7 m apart
        x0, x1, y0, y1 = flow.initial_area
        for _try in range(100):
            cand = (float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1)))
            if all(math.dist(cand, q) >= 0.7 for q in placed):
                break
        placed.append(cand)
    n_init = len(placed)
    t = 0.0 if n_init else flow.first_s
    k = 0
    while t < end_s:
        ei = entries[_pick(rng, [flow.doors[i].weight for i in entries])]
        door_in = flow.doors[ei]
        start = placed[k] if k < n_init else _jitter(door_in.at, door_in.spread_m, rng)
        n_vis = int(rng.integers(flow.visits[0], flow.visits[1] + 1)) if flow.places else 0
        avail = list(range(len(flow.places)))
        goals: list[Goal] = []
        est = 0.0
        speed = float(np.clip(rng.normal(*flow.speed), *flow.speed_clip))
        last = start
        for _ in range(min(n_vis, len(avail))):
            pi = avail.pop(_pick(rng, [flow.places[i].weight for i in avail]))
            pl = flow.places[pi]
            if rng.uniform() >= pl.share:
                continue
            xy = _jitter(pl.at, pl.radius_m, rng) if pl.kind != "queue" else (float(pl.at[0]), float(pl.at[1]))
            pause = float(rng.uniform(*pl.pause_s)) if pl.kind != "pass" else 0.0
            goals.append(Goal(xy[0], xy[1], pl.kind, pause, queue_base + pi if pl.kind == "queue" else -1, pl.queue_step))
            est += math.dist(last, xy) / speed + pause + 2.0
            last = xy
        if rng.uniform() < flow.same_door_prob and door_in.exit and goals:
            xi = ei
        else:
            others = [i for i in exits if i != ei] or exits
            xi = others[_pick(rng, [flow.doors[i].weight for i in others])]
        end = _jitter(flow.doors[xi].at, flow.doors[xi].spread_m, rng)
        goals.append(Goal(end[0], end[1], "exit"))
        est += math.dist(last, end) / speed
        present = sum(1 for s, e in busy if s <= t < e)
        if present < flow.max_people or k < n_init:
            plans.append(Plan(t, start, speed, tuple(goals)))
            busy.append((t, t + est))
        k += 1
        if k == n_init:
            t = flow.first_s
        if k > n_init:
            t += float(rng.uniform(*flow.arrival_s))
    return plans
