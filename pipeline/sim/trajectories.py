"""Pedestrian trajectory simulator and dataset builder (dissertation III.D, Tables II and VI).

Pedestrians enter the area at random boundary points heading inwards, one every 2-8 s, walk at
0.5-2.0 m/s with Gaussian noise on speed and heading, turn sharply (1 % per step, up to
+-45 deg), pause (0.5 % per step, 2-20 s) and then walk on, and end when they leave the area.
All randomness comes from the `numpy.random.Generator` passed in.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, model_validator

DATASET_COLUMNS: tuple[str, ...] = ("t", "id", "x", "y", "vx", "vy", "x_025s", "y_025s", "x_1s", "y_1s")


class TrajectoryParams(BaseModel):
    """All parameters of the trajectory simulator (defaults: the dissertation's text)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    x_range: tuple[float, float] = (-3.0, 3.0)
    y_range: tuple[float, float] = (0.1, 3.6)
    rate_hz: float = Field(default=4.0, gt=0.0)
    spawn_interval_s: tuple[float, float] = (2.0, 8.0)
    speed_range: tuple[float, float] = (0.5, 2.0)
    speed_noise_std: float = Field(default=0.05, ge=0.0, description="m/s per step, around the walker's own speed")
    heading_noise_std_deg: float = Field(default=3.0, ge=0.0, description="deg per step")
    entry_spread_deg: float = Field(default=60.0, ge=0.0, le=90.0, description="entry heading +- around the inward normal")
    turn_prob: float = Field(default=0.01, ge=0.0, le=1.0)
    turn_max_deg: float = Field(default=45.0, ge=0.0, le=180.0)
    pause_prob: float = Field(default=0.005, ge=0.0, le=1.0)
    pause_s: tuple[float, float] = (2.0, 20.0)
    first_spawn_s: float = Field(default=0.0, ge=0.0)

    @model_validator(mode="after")
    def _check(self) -> TrajectoryParams:
        for name in ("x_range", "y_range", "spawn_interval_s", "speed_range", "pause_s"):
            lo, hi = getattr(self, name)
            if not lo <= hi:
                raise ValueError(f"{name}: min {lo} must not exceed max {hi}")
        if self.x_range[0] == self.x_range[1] or self.y_range[0] == self.y_range[1]:
            raise ValueError("x_range/y_range: the area must have a non-zero size")
        if self.spawn_interval_s[0] <= 0:
            raise ValueError("spawn_interval_s: must be positive")
        return self

    @property
    def dt(self) -> float:
        """Seconds per step."""
        return 1.0 / self.rate_hz


@dataclass(frozen=True)
class Trajectory:
    """One pedestrian from entering to leaving (or the end of the simulation).

    Attributes:
        id: pedestrian id (1, 2, ... in spawn order).
        step0: global step index of the first sample (t = step * dt).
        xy: positions, shape (n, 2), metres.
        v: velocity applied from each sample to the next, shape (n, 2), m/s (0 while paused).
        paused: shape (n,), True while the pedestrian is standing.
    """

    id: int
    step0: int
    xy: NDArray[np.float64]
    v: NDArray[np.float64]
    paused: NDArray[np.bool_]


@dataclass
class _Walker:
    id: int
    step0: int
    pos: NDArray[np.float64]
    heading: float
    base_speed: float
    pause_left: int
    resumed: bool
    xs: list[NDArray[np.float64]]
    vs: list[NDArray[np.float64]]
    ps: list[bool]


def _inside(p: NDArray[np.float64], prm: TrajectoryParams) -> bool:
    return bool(prm.x_range[0] <= p[0] <= prm.x_range[1] and prm.y_range[0] <= p[1] <= prm.y_range[1])


def _spawn(pid: int, step: int, prm: TrajectoryParams, rng: np.random.Generator) -> _Walker:
    (x0, x1), (y0, y1) = prm.x_range, prm.y_range
    w, h = x1 - x0, y1 - y0
    s = rng.uniform(0.0, 2 * (w + h))
    if s < w:  # near edge y = y0, inward +y
        pos, normal = np.array([x0 + s, y0]), math.pi / 2
    elif s < w + h:  # right edge, inward -x
        pos, normal = np.array([x1, y0 + (s - w)]), math.pi
    elif s < 2 * w + h:  # far edge, inward -y
        pos, normal = np.array([x1 - (s - w - h), y1]), -math.pi / 2
    else:  # left edge, inward +x
        pos, normal = np.array([x0, y1 - (s - 2 * w - h)]), 0.0
    spread = math.radians(prm.entry_spread_deg)
    heading = normal + rng.uniform(-spread, spread)
    speed = rng.uniform(*prm.speed_range)
    return _Walker(pid, step, pos.astype(np.float64), heading, speed, 0, False, [], [], [])


def simulate(prm: TrajectoryParams, duration_s: float, rng: np.random.Generator) -> list[Trajectory]:
    """Run the simulator for ``duration_s`` seconds; trajectories in spawn order.

    Each step a walker records its position and the velocity it then moves with; a walker whose
    next position falls outside the area ends (that position is not recorded).
    """
    dt = prm.dt
    n_steps = int(round(duration_s * prm.rate_hz))
    next_spawn = int(round(prm.first_spawn_s * prm.rate_hz))
    active: list[_Walker] = []
    done: list[_Walker] = []
    pid = 0
    hn = math.radians(prm.heading_noise_std_deg)
    tmax = math.radians(prm.turn_max_deg)
    lo, hi = prm.speed_range
    for step in range(n_steps):
        if step >= next_spawn:
            pid += 1
            active.append(_spawn(pid, step, prm, rng))
            gap = rng.uniform(*prm.spawn_interval_s)
            next_spawn = step + max(1, int(round(gap * prm.rate_hz)))
        still: list[_Walker] = []
        for w in active:
            if w.pause_left > 0:
                v = np.zeros(2)
                w.pause_left -= 1
                w.resumed = w.pause_left == 0
                paused = True
            else:
                if not w.resumed and rng.random() < prm.pause_prob:
                    n = int(round(rng.uniform(*prm.pause_s) * prm.rate_hz))
                    w.pause_left = max(1, n) - 1
                    v = np.zeros(2)
                    paused = True
                else:
                    w.heading += rng.normal(0.0, hn)
                    if rng.random() < prm.turn_prob:
                        w.heading += rng.uniform(-tmax, tmax)
                    speed = float(np.clip(w.base_speed + rng.normal(0.0, prm.speed_noise_std), lo, hi))
                    v = speed * np.array([math.cos(w.heading), math.sin(w.heading)])
                    paused = False
                    w.resumed = False
            w.xs.append(w.pos.copy())
            w.vs.append(v)
            w.ps.append(paused)
            nxt = w.pos + v * dt
            if _inside(nxt, prm):
                w.pos = nxt
                still.append(w)
            else:
                done.append(w)
        active = still
    done.extend(active)
    done.sort(key=lambda w: w.id)
    return [
        Trajectory(w.id, w.step0, np.array(w.xs), np.array(w.vs), np.array(w.ps, dtype=bool))
        for w in done
        if w.xs
    ]


def dataset_rows(trajs: list[Trajectory], prm: TrajectoryParams) -> list[dict[str, float | int | None]]:
    """Rows of Tables II/VI grouped per pedestrian in time order.

    ``x_025s, y_025s`` are the same pedestrian 1 step later, ``x_1s, y_1s`` ``rate_hz`` steps
    (1 s) later; None where the pedestrian has no such future sample.
    """
    k1 = int(round(prm.rate_hz * 1.0))
    k025 = int(round(prm.rate_hz * 0.25))
    rows: list[dict[str, float | int | None]] = []
    for tr in trajs:
        n = len(tr.xy)
        for i in range(n):
            f1 = tr.xy[i + k025] if i + k025 < n else None
            f4 = tr.xy[i + k1] if i + k1 < n else None
            rows.append(
                {
                    "t": (tr.step0 + i) * prm.dt,
                    "id": tr.id,
                    "x": float(tr.xy[i, 0]),
                    "y": float(tr.xy[i, 1]),
                    "vx": float(tr.v[i, 0]),
                    "vy": float(tr.v[i, 1]),
                    "x_025s": None if f1 is None else float(f1[0]),
                    "y_025s": None if f1 is None else float(f1[1]),
                    "x_1s": None if f4 is None else float(f4[0]),
                    "y_1s": None if f4 is None else float(f4[1]),
                }
            )
    return rows


def _fmt(v: float | int | None, nd: int) -> str:
    if v is None:
        return ""
    if isinstance(v, int):
        return str(v)
    return f"{v:.{nd}f}"


def write_dataset(rows: list[dict[str, float | int | None]], path: str | Path) -> None:
    """Write dataset rows as CSV (``DATASET_COLUMNS``; empty cells = no label)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    with p.open("w", newline="", encoding="utf-8") as fh:
        wr = csv.writer(fh)
        wr.writerow(DATASET_COLUMNS)
        for r in rows:
            wr.writerow([_fmt(r["t"], 2), _fmt(r["id"], 0)] + [_fmt(r[c], 4) for c in DATASET_COLUMNS[2:]])


def summary(trajs: list[Trajectory], prm: TrajectoryParams) -> dict[str, float]:
    """Counts for the docs: pedestrians (= sequences), rows, labelled rows, share paused."""
    n_rows = sum(len(t.xy) for t in trajs)
    k1 = int(round(prm.rate_hz))
    labelled = sum(max(0, len(t.xy) - k1) for t in trajs)
    paused = sum(int(t.paused.sum()) for t in trajs)
    return {
        "sequences": float(len(trajs)),
        "rows": float(n_rows),
        "labelled_rows_1s": float(labelled),
        "paused_share": paused / n_rows if n_rows else 0.0,
        "mean_length_s": (n_rows / len(trajs) / prm.rate_hz) if trajs else 0.0,
    }
