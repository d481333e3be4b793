"""Goal-directed walkers with smooth dynamics (a social-force model), calibrated on real motion.

Each walker follows a *plan*: a start time and a list of goals (walk past a point, stop at a
point for a while, stand in a queue, leave through an exit). Every ``dt_s`` the walker's
acceleration is

    a = (v_desired - v) / tau + sum_j f_social(j) + sum_walls f_obstacle

with ``v_desired`` = desired speed x unit vector to the goal (turned by a slow random sway),
capped at sqrt(2 ``stop_decel`` d) at a distance d from a goal where the walker will stop
(people slow down before they stop; a stopping walker brakes at most at ``max_accel``), then
bounded: |a| <= ``max_accel`` and the heading turns by at most
``max_turn_deg_s`` per second while walking. ``f_social`` pushes a walker away from where
another walker will be at their closest approach within ``horizon_s`` (anticipation; stronger
in front than behind, plus a small bias to the right so that two people meeting head-on both
step aside the same way). Obstacles (box edges, walls) repel with a short exponential force.
A standing walker (paused, queueing) is not pushed: the others walk round it.

All randomness (sway, speed fluctuation) comes from the generator passed in. Calibration
against the UCY recordings: docs/simulator.md ("Walker model"), `pipeline.sim.motion_stats`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field

F64 = NDArray[np.float64]
GoalKind = Literal["pass", "stop", "queue", "exit"]


class WalkerModel(BaseModel):
    """Parameters of the walker dynamics (defaults: calibrated, see docs/simulator.md)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    dt_s: float = Field(default=0.05, gt=0.0, le=0.25, description="integration step (s)")
    tau_s: float = Field(default=1.5, gt=0.0, description="relaxation time towards the desired velocity (s)")
    brake_tau_s: float = Field(default=0.3, gt=0.0, description="relaxation time while braking for a stop (s)")
    max_accel: float = Field(default=0.8, gt=0.0, description="bound on |acceleration| (m/s^2)")
    max_turn_deg_s: float = Field(default=45.0, gt=0.0, description="bound on the turn rate while walking (deg/s)")
    stop_decel: float = Field(default=0.35, gt=0.0, description="deceleration planned towards a stop (m/s^2)")
    arrive_m: float = Field(default=0.1, gt=0.0, description="a stop is reached within this distance")
    blocked_m: float = Field(default=0.8, gt=0.0, description="...or within this distance when held back below 0.1 m/s for 1 s")
    pass_radius_m: float = Field(default=0.6, gt=0.0, description="a pass-by goal is done within this distance (corners cut)")
    sway_deg: float = Field(default=2.0, ge=0.0, description="sd of the slow random turn of the desired heading (deg)")
    sway_tc_s: float = Field(default=3.0, gt=0.0, description="correlation time of the sway (s)")
    speed_fluct: float = Field(default=0.06, ge=0.0, description="sd of the slow relative fluctuation of the desired speed")
    speed_tc_s: float = Field(default=4.0, gt=0.0, description="correlation time of the speed fluctuation (s)")
    social_a: float = Field(default=1.6, ge=0.0, description="strength of the walker-walker push (m/s^2)")
    social_b_m: float = Field(default=0.3, gt=0.0, description="range of the walker-walker push (m)")
    social_r_m: float = Field(default=0.5, ge=0.0, description="comfortable centre distance between two walkers (m)")
    horizon_s: float = Field(default=1.5, ge=0.0, description="look-ahead of the anticipation (s)")
    anisotropy: float = Field(default=0.35, ge=0.0, le=1.0, description="weight of a push from behind (front = 1)")
    keep_right: float = Field(default=0.3, ge=0.0, le=1.0, description="sideways (rightward) share of a frontal push")
    obstacle_a: float = Field(default=2.0, ge=0.0, description="strength of the wall/box push (m/s^2)")
    obstacle_b_m: float = Field(default=0.1, gt=0.0, description="range of the wall/box push (m)")
    obstacle_r_m: float = Field(default=0.25, ge=0.0, description="comfortable distance to a wall/box face (m)")
    max_speed_factor: float = Field(default=1.4, gt=1.0, description="speed cap as a multiple of the desired speed")


@dataclass(frozen=True)
class Goal:
    """One goal of a plan: position (m), kind, pause at a stop (s), queue index and step."""

    x: float
    y: float
    kind: GoalKind = "pass"
    pause_s: float = 0.0
    queue: int = -1
    queue_step: tuple[float, float] = (0.0, 0.0)


@dataclass(frozen=True)
class Plan:
    """A walker's plan: start time (s), start position (m), desired speed (m/s), goals.

    After the last goal the walker disappears when it is an ``exit``; otherwise it stays
    (standing) until the end of the simulation.
    """

    start_s: float
    start: tuple[float, float]
    speed: float
    goals: tuple[Goal, ...]


@dataclass
class _Agent:
    plan: Plan
    p: F64
    v: F64
    gi: int = 0
    pause_left: float = 0.0
    active: bool = False
    done: bool = False
    sway: float = 0.0
    sfl: float = 0.0
    slow_s: float = 0.0
    ts: list[float] = field(default_factory=list)
    xs: list[F64] = field(default_factory=list)


def _segment_push(p: F64, seg: F64, prm: WalkerModel) -> F64:
    """Sum of the obstacle pushes on a walker at ``p`` (2,) from segments (E, 4)."""
    if seg.shape[0] == 0:
        return np.zeros(2)
    a = seg[:, :2]
    e = seg[:, 2:] - a
    ll = np.maximum(np.einsum("ij,ij->i", e, e), 1e-12)
    u = np.clip(np.einsum("ij,ij->i", p[None, :] - a, e) / ll, 0.0, 1.0)
    q = a + u[:, None] * e
    d = p[None, :] - q
    r = np.hypot(d[:, 0], d[:, 1])
    near = r < 1.0
    if not near.any():
        return np.zeros(2)
    n = d[near] / np.maximum(r[near], 1e-6)[:, None]
    mag = prm.obstacle_a * np.exp((prm.obstacle_r_m - r[near]) / prm.obstacle_b_m)
    return np.asarray((n * mag[:, None]).sum(axis=0))


def simulate_walkers(
    plans: list[Plan],
    end_s: float,
    prm: WalkerModel,
    rng: np.random.Generator,
    obstacles: F64 | None = None,
) -> list[tuple[F64, F64]]:
    """Integrate all plans together up to ``end_s``; per plan (t (n,), xy (n, 2)) keyframes
    every ``dt_s`` from its start to its exit (or ``end_s``). A plan that never starts gets a
    single keyframe pair at its start (inactive for the renderer after ``end_s``)."""
    dt = prm.dt_s
    seg = np.zeros((0, 4)) if obstacles is None else np.asarray(obstacles, dtype=np.float64).reshape(-1, 4)
    agents = [_Agent(pl, np.asarray(pl.start, dtype=np.float64), np.zeros(2)) for pl in plans]
    queues: dict[int, list[int]] = {}
    n_steps = int(math.floor(end_s / dt + 1e-9)) + 1
    a_sw = math.exp(-dt / prm.sway_tc_s)
    a_sp = math.exp(-dt / prm.speed_tc_s)
    sw_sd = math.radians(prm.sway_deg) * math.sqrt(1 - a_sw**2)
    sp_sd = prm.speed_fluct * math.sqrt(1 - a_sp**2)
    max_turn = math.radians(prm.max_turn_deg_s) * dt
    for k in range(n_steps):
        t = k * dt
        for i, ag in enumerate(agents):
            if not ag.active and not ag.done and ag.plan.start_s <= t + 1e-9:
                ag.active = True
                ag.sway = float(rng.normal(0.0, math.radians(prm.sway_deg)))
                ag.sfl = float(rng.normal(0.0, prm.speed_fluct))
                # initial velocity: walking towards the first goal at the desired speed
                if ag.plan.goals:
                    g0 = ag.plan.goals[0]
                    d0 = np.array([g0.x, g0.y]) - ag.p
                    r0 = float(np.hypot(*d0))
                    if r0 > 1e-6:
                        ag.v = d0 / r0 * min(ag.plan.speed, math.sqrt(2 * prm.stop_decel * r0))
                _join_queue(ag, i, queues)
        act = [i for i, ag in enumerate(agents) if ag.active]
        for i in act:
            agents[i].ts.append(t)
            agents[i].xs.append(agents[i].p.copy())
        if k == n_steps - 1:
            break
        P = np.array([agents[i].p for i in act]).reshape(-1, 2)
        V = np.array([agents[i].v for i in act]).reshape(-1, 2)
        standing = np.array([agents[i].pause_left > 0 or _is_waiting(agents[i], i, queues) for i in act], dtype=bool)
        new_v: dict[int, F64] = {}
        for a_idx, i in enumerate(act):
            ag = agents[i]
            ag.sway = a_sw * ag.sway + float(rng.normal(0.0, sw_sd))
            ag.sfl = a_sp * ag.sfl + float(rng.normal(0.0, sp_sd))
            if ag.pause_left > 0:
                ag.pause_left -= dt
                new_v[i] = _brake(ag.v, prm.max_accel * dt)
                if ag.pause_left <= 1e-9:
                    ag.pause_left = 0.0
                    _leave_goal(ag, i, queues)
                continue
            if ag.gi >= len(ag.plan.goals):  # plan finished, not an exit: stand
                new_v[i] = _brake(ag.v, prm.max_accel * dt)
                continue
            goal = ag.plan.goals[ag.gi]
            gxy = _goal_point(goal, i, queues)
            d = gxy - ag.p
            dist = float(np.hypot(*d))
            stops = goal.kind in ("stop", "queue") or (goal.kind == "pass" and ag.gi == len(ag.plan.goals) - 1)
            v0 = ag.plan.speed * (1.0 + ag.sfl)
            if stops:
                v0 = min(v0, math.sqrt(2 * prm.stop_decel * max(dist - 0.5 * prm.arrive_m, 0.0)))
            if dist > 1e-6:
                c, s = math.cos(ag.sway), math.sin(ag.sway)
                e = np.array([c * d[0] - s * d[1], s * d[0] + c * d[1]]) / dist
            else:
                e = np.zeros(2)
            # braking for a planned stop follows the stopping profile closely (people plan
            # their stops); otherwise the velocity relaxes with tau_s
            tau = prm.brake_tau_s if stops and v0 < float(np.hypot(*ag.v)) else prm.tau_s
            acc = (v0 * e - ag.v) / tau
            # people in a queue accept being close to the one ahead
            f_soc = _social(a_idx, P, V, standing, e, prm) * (0.2 if goal.kind == "queue" else 1.0)
            acc = acc + f_soc + _segment_push(ag.p, seg, prm)
            am = float(np.hypot(*acc))
            if am > prm.max_accel:
                acc *= prm.max_accel / am
            v = ag.v + acc * dt
            sp_old = float(np.hypot(*ag.v))
            sp_new = float(np.hypot(*v))
            if sp_old > 0.3 and sp_new > 1e-6:
                h_old = math.atan2(ag.v[1], ag.v[0])
                dh = (math.atan2(v[1], v[0]) - h_old + math.pi) % (2 * math.pi) - math.pi
                if abs(dh) > max_turn:
                    h = h_old + math.copysign(max_turn, dh)
                    v = sp_new * np.array([math.cos(h), math.sin(h)])
            vmax = prm.max_speed_factor * ag.plan.speed
            sp_new = float(np.hypot(*v))
            if sp_new > vmax:
                v *= vmax / sp_new
            new_v[i] = v
            # goal bookkeeping
            if goal.kind == "pass" and ag.gi < len(ag.plan.goals) - 1 and dist < prm.pass_radius_m and not stops:
                ag.gi += 1
                _join_queue(ag, i, queues)
            elif goal.kind == "exit" and (dist < 2 * prm.arrive_m or (dist < prm.pass_radius_m and float(np.dot(ag.v, d)) <= 0.0)):
                ag.done = True  # reached, or passing it (no circling round an exit point)
            ag.slow_s = ag.slow_s + dt if sp_new < 0.1 else 0.0
            if goal.kind == "queue":  # a queue slot moves up: only being there counts
                arrived = dist < 2 * prm.arrive_m
            else:
                arrived = dist < prm.arrive_m or (dist < prm.blocked_m and ag.slow_s > 1.0)
            if stops and arrived:
                if goal.kind == "queue" and queues.get(goal.queue, [i])[0] != i:
                    new_v[i] = _brake(ag.v, prm.max_accel * dt)  # waits at its slot behind someone
                elif goal.pause_s > 0 or goal.kind == "queue":
                    ag.pause_left = max(goal.pause_s, dt)
                    new_v[i] = _brake(ag.v, prm.max_accel * dt)
                else:
                    ag.gi += 1
                    _join_queue(ag, i, queues)
        for i in act:
            ag = agents[i]
            ag.v = new_v[i]
            ag.p = ag.p + ag.v * dt
            if ag.done:
                ag.active = False
    out: list[tuple[F64, F64]] = []
    for ag in agents:
        if len(ag.ts) >= 2:
            out.append((np.asarray(ag.ts), np.asarray(ag.xs)))
        elif len(ag.ts) == 1:
            out.append((np.array([ag.ts[0], ag.ts[0] + dt]), np.array([ag.xs[0], ag.xs[0]])))
        else:
            s = max(ag.plan.start_s, end_s + dt)
            out.append((np.array([s, s + dt]), np.array([ag.p, ag.p])))
    return out


def _brake(v: F64, dv: float) -> F64:
    """Velocity ``v`` reduced by at most ``dv`` (m/s) towards standstill."""
    sp = float(np.hypot(*v))
    return np.zeros(2) if sp <= dv else np.asarray(v * (1.0 - dv / sp))


def _goal_point(goal: Goal, i: int, queues: dict[int, list[int]]) -> F64:
    if goal.kind != "queue":
        return np.array([goal.x, goal.y])
    q = queues.get(goal.queue, [])
    rank = q.index(i) if i in q else len(q)
    return np.array([goal.x + rank * goal.queue_step[0], goal.y + rank * goal.queue_step[1]])


def _is_waiting(ag: _Agent, i: int, queues: dict[int, list[int]]) -> bool:
    if ag.gi >= len(ag.plan.goals):
        return True
    g = ag.plan.goals[ag.gi]
    return g.kind == "queue" and float(np.hypot(*(_goal_point(g, i, queues) - ag.p))) < 0.2


def _join_queue(ag: _Agent, i: int, queues: dict[int, list[int]]) -> None:
    if ag.gi < len(ag.plan.goals):
        g = ag.plan.goals[ag.gi]
        if g.kind == "queue":
            q = queues.setdefault(g.queue, [])
            if i not in q:
                q.append(i)


def _leave_goal(ag: _Agent, i: int, queues: dict[int, list[int]]) -> None:
    g = ag.plan.goals[ag.gi]
    if g.kind == "queue" and i in queues.get(g.queue, []):
        queues[g.queue].remove(i)
    ag.gi += 1
    _join_queue(ag, i, queues)


def _social(a: int, P: F64, V: F64, standing: NDArray[np.bool_], e: F64, prm: WalkerModel) -> F64:
    """Push on walker ``a`` from all others: anticipated closest approach within the horizon."""
    n = P.shape[0]
    if n < 2 or prm.social_a == 0.0:
        return np.zeros(2)
    others = np.arange(n) != a
    rel = P[a][None, :] - P[others]  # (M, 2) from others to me
    vrel = V[a][None, :] - np.where(standing[others, None], 0.0, V[others])
    vv = np.einsum("ij,ij->i", vrel, vrel)
    tstar = np.where(vv > 1e-9, -np.einsum("ij,ij->i", rel, vrel) / np.maximum(vv, 1e-9), 0.0)
    tstar = np.clip(tstar, 0.0, prm.horizon_s)
    fut = rel + vrel * tstar[:, None]
    d = np.hypot(fut[:, 0], fut[:, 1])
    now = np.hypot(rel[:, 0], rel[:, 1])
    close = now < 4.0
    if not close.any():
        return np.zeros(2)
    fut, d, tstar, rel, now = fut[close], d[close], tstar[close], rel[close], now[close]
    n_dir = np.where(d[:, None] > 1e-6, fut / np.maximum(d, 1e-6)[:, None], rel / np.maximum(now, 1e-6)[:, None])
    mag = prm.social_a * np.exp((prm.social_r_m - d) / prm.social_b_m) / (1.0 + tstar)
    # anisotropy: others in front (along my heading) count fully, behind less
    cos_phi = -(rel / np.maximum(now, 1e-6)[:, None]) @ e
    w = prm.anisotropy + (1.0 - prm.anisotropy) * 0.5 * (1.0 + cos_phi)
    f = n_dir * (mag * w)[:, None]
    # keep right: part of a frontal push goes to my right (heading turned by -90 deg)
    right = np.array([e[1], -e[0]])
    front = np.clip(cos_phi, 0.0, 1.0)
    f = f + right[None, :] * (prm.keep_right * mag * front)[:, None]
    return np.asarray(f.sum(axis=0))
