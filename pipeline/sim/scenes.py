"""Scene descriptions (editable JSON in ``pipeline/sim/scenes/``) and walker paths.

A scene is static structure (walls, boxes such as a car or a desk, point reflectors), walkers
and optional physics overrides. Coordinates are metres in the sensor frame: the sensor at
(0, 0), x to the right, y straight ahead (away from the sensor), heights above the floor.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, ValidationError, model_validator

from pipeline.sim.flows import Flow, flow_plans
from pipeline.sim.physics import PhysicsParams
from pipeline.sim.walkers import Goal, Plan, WalkerModel, simulate_walkers

SCENES_DIR = Path(__file__).resolve().parent / "scenes"

Point = tuple[float, float]


class SceneError(ValueError):
    """A scene could not be found or is invalid; the message names the file and field."""


class Face(BaseModel):
    """A flat vertical face (wall, panel) seen from above as the segment p0-p1."""

    model_config = ConfigDict(extra="forbid")

    name: str = "wall"
    p0: Point
    p1: Point
    height: tuple[float, float] = (0.0, 2.4)
    specular: float = Field(default=1.0, ge=0.0, description="strength of the specular (image-source) echo")
    diffuse: float = Field(default=0.15, ge=0.0, description="strength of rough facets along the face")
    edge_glint: float = Field(default=0.3, ge=0.0, description="strength of the two end-point glints")
    mirror: float = Field(default=0.0, ge=0.0, le=1.0, description="mirror coefficient for ghosts of walkers")


class Box(BaseModel):
    """A box-shaped object (car, desk, cabinet): four faces around a rotated rectangle."""

    model_config = ConfigDict(extra="forbid")

    name: str = "box"
    kind: Literal["car", "desk", "box"] = "box"
    center: Point
    size: tuple[float, float] = Field(description="length along the box's own x, width along its y (m)")
    yaw_deg: float = 0.0
    height: tuple[float, float] = (0.0, 0.75)
    specular: float = Field(default=1.0, ge=0.0)
    diffuse: float = Field(default=0.15, ge=0.0)
    edge_glint: float = Field(default=0.4, ge=0.0)
    mirror: float = Field(default=0.0, ge=0.0, le=1.0)
    occludes: bool = True
    glints: list[tuple[float, float, float]] = Field(
        default_factory=list, description="extra point reflectors (x, y, strength) in scene coordinates"
    )

    def corners(self) -> NDArray[np.float64]:
        """The four corners, shape (4, 2), counter-clockwise."""
        L, W = self.size
        c, s = math.cos(math.radians(self.yaw_deg)), math.sin(math.radians(self.yaw_deg))
        loc = np.array([[-L / 2, -W / 2], [L / 2, -W / 2], [L / 2, W / 2], [-L / 2, W / 2]])
        rot = np.array([[c, -s], [s, c]])
        return loc @ rot.T + np.asarray(self.center)

    def faces(self) -> list[Face]:
        """The box's faces as `Face` segments (all four; the renderer keeps the lit ones)."""
        cs = self.corners()
        out = []
        for i in range(4):
            p0, p1 = cs[i], cs[(i + 1) % 4]
            out.append(
                Face(
                    name=f"{self.name}.face{i}",
                    p0=(float(p0[0]), float(p0[1])),
                    p1=(float(p1[0]), float(p1[1])),
                    height=self.height,
                    specular=self.specular,
                    diffuse=self.diffuse,
                    edge_glint=self.edge_glint,
                    mirror=self.mirror,
                )
            )
        return out


class Reflector(BaseModel):
    """A point-like static reflector (pole, corner, table leg)."""

    model_config = ConfigDict(extra="forbid")

    name: str = "point"
    at: Point
    strength: float = Field(default=0.5, ge=0.0)
    shape: Literal["point", "cylinder"] = "cylinder"
    height: float = 0.6


class Clutter(BaseModel):
    """``count`` small static reflectors (chair and table legs, bags, bins, skirting, floor
    joints) at uniform random points of ``area``, strengths uniform in ``strength``: weak,
    scattered echoes that fill the image as in the real frames. The layout is part of the
    scene: drawn from ``layout_seed`` (the same in every session of the scene)."""

    model_config = ConfigDict(extra="forbid")

    name: str = "clutter"
    count: int = Field(default=20, ge=0, le=500)
    area: tuple[float, float, float, float] = Field(default=(-3.0, 3.0, 1.0, 4.0), description="x0, x1, y0, y1 (m)")
    strength: tuple[float, float] = Field(default=(0.05, 0.2))
    height: tuple[float, float] = Field(default=(0.0, 0.8))
    shape: Literal["point", "cylinder"] = "point"
    layout_seed: int = Field(default=0, ge=0)

    @model_validator(mode="after")
    def _check(self) -> Clutter:
        x0, x1, y0, y1 = self.area
        if not (x0 <= x1 and y0 <= y1):
            raise ValueError(f"area: expected x0 <= x1 and y0 <= y1, got {self.area}")
        if not 0 <= self.strength[0] <= self.strength[1]:
            raise ValueError(f"strength: expected 0 <= min <= max, got {self.strength}")
        return self


class Pause(BaseModel):
    """Stand still for ``seconds`` on reaching waypoint ``at`` (index into the waypoints)."""

    model_config = ConfigDict(extra="forbid")

    at: int = Field(ge=0)
    seconds: float = Field(gt=0.0)


class Walker(BaseModel):
    """One pedestrian: explicit waypoints, or random waypoints inside ``area``.

    With ``random_duration_s`` > 0 the walker starts at ``waypoints[0]`` (the entry), then walks
    to random points of ``area`` (with random pauses) for that long, then to ``waypoints[-1]``.
    """

    model_config = ConfigDict(extra="forbid")

    name: str = ""
    start_s: float = Field(default=0.0, ge=0.0)
    waypoints: list[Point] = Field(min_length=1)
    speed: float = Field(default=1.2, gt=0.0, le=3.0)
    speed_jitter: float = Field(default=0.1, ge=0.0, le=0.5, description="relative, drawn per leg")
    pauses: list[Pause] = Field(default_factory=list)
    repeat: bool = Field(default=False, description="walk the waypoints back and forth until the end")
    random_duration_s: float = Field(default=0.0, ge=0.0)
    area: tuple[float, float, float, float] = Field(default=(-1.5, 1.5, 1.2, 3.2), description="x0, x1, y0, y1")
    random_pause_prob: float = Field(default=0.15, ge=0.0, le=1.0)
    random_pause_s: tuple[float, float] = (1.0, 5.0)
    min_leg_m: float = Field(default=1.0, ge=0.0)
    torso_radius: float = Field(default=0.16, gt=0.05, le=0.4)
    reflectivity: float = Field(default=1.0, ge=0.0)

    @model_validator(mode="after")
    def _check(self) -> Walker:
        if self.random_duration_s == 0 and len(self.waypoints) < 2 and not self.pauses:
            raise ValueError("waypoints: a walker needs 2+ waypoints, a pause, or random_duration_s")
        for p in self.pauses:
            if p.at >= len(self.waypoints):
                raise ValueError(f"pauses: waypoint index {p.at} out of range ({len(self.waypoints)} waypoints)")
        return self


class Scene(BaseModel):
    """A whole scene: static structure, walkers (scripted, arriving in a flow, or replayed from
    a trajectory file), physics overrides."""

    model_config = ConfigDict(extra="forbid")

    name: str
    description: str = ""
    walls: list[Face] = Field(default_factory=list)
    boxes: list[Box] = Field(default_factory=list)
    reflectors: list[Reflector] = Field(default_factory=list)
    clutter: list[Clutter] = Field(default_factory=list)
    walkers: list[Walker] = Field(default_factory=list)
    motion: Literal["social", "schedule"] = Field(
        default="social",
        description="social: walkers follow their waypoints as goals with the smooth dynamics of "
        "`walker_model` (pipeline/sim/walkers.py); schedule: the piecewise-linear paths of "
        "simulator 1.3 (instant turns), kept apart by `min_separation_m`",
    )
    walker_model: WalkerModel = Field(default_factory=WalkerModel)
    flow: Flow | None = Field(default=None, description="people arriving through doors, visiting places, leaving")
    trajectories: str | None = Field(
        default=None,
        description="replay recorded motion: a t,id,x,y CSV (seconds, sensor metres), relative "
        "to the scene file; replaces walkers and flow",
    )
    _base_dir: Path | None = PrivateAttr(default=None)
    min_separation_m: float = Field(
        default=0.0,
        ge=0.0,
        le=2.0,
        description="walkers keep at least this distance between their centres (m): they "
        "sidestep (keeping right) and push each other aside instead of walking through one "
        "another; 0 = independent paths (walkers may overlap)",
    )
    physics: PhysicsParams = Field(default_factory=PhysicsParams)

    @model_validator(mode="after")
    def _check_sources(self) -> Scene:
        if self.trajectories is not None and (self.walkers or self.flow is not None):
            raise ValueError("trajectories: a replayed scene takes its walkers from the file; remove walkers and flow")
        return self

    def __eq__(self, other: object) -> bool:
        """Equal content (the folder a scene was loaded from does not count)."""
        return isinstance(other, Scene) and self.model_dump() == other.model_dump()

    __hash__ = None  # type: ignore[assignment]

    def trajectories_path(self) -> Path | None:
        """The trajectory file, resolved against the scene file's folder (or the working directory)."""
        if self.trajectories is None:
            return None
        p = Path(self.trajectories)
        if not p.is_absolute() and self._base_dir is not None:
            p = self._base_dir / p
        return p


def scene_names() -> list[str]:
    """Names of the bundled scenes."""
    return sorted(p.stem for p in SCENES_DIR.glob("*.json"))


def load_scene(name_or_path: str | Path) -> Scene:
    """A bundled scene by name (``lab``, ``corridor``, ...) or a scene JSON file by path.

    Raises `SceneError` naming the file and the offending field.
    """
    p = Path(name_or_path)
    if not p.suffix and not p.exists():
        p = SCENES_DIR / f"{name_or_path}.json"
        if not p.is_file():
            raise SceneError(f"unknown scene {name_or_path!r}; bundled scenes: {', '.join(scene_names())}")
    try:
        data: Any = json.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise SceneError(f"{p}: cannot read ({exc.strerror})") from exc
    except json.JSONDecodeError as exc:
        raise SceneError(f"{p}: not valid JSON: {exc}") from exc
    try:
        scene = Scene.model_validate(data)
        scene._base_dir = p.resolve().parent
        return scene
    except ValidationError as exc:
        parts = []
        for err in exc.errors():
            loc = ".".join(str(x) for x in err["loc"])
            parts.append(f"{loc}: {err['msg']}")
        raise SceneError(f"{p}: invalid scene: " + "; ".join(parts)) from exc


@dataclass(frozen=True)
class WalkerPath:
    """A walker's piecewise-linear path.

    Attributes:
        id: pedestrian id (1-based, scene order).
        t: keyframe times (s), shape (n,), increasing.
        xy: keyframe positions (m), shape (n, 2).
        spec: the walker's description.
    """

    id: int
    t: NDArray[np.float64]
    xy: NDArray[np.float64]
    spec: Walker

    def active(self, t: float) -> bool:
        """Whether the walker exists at time t."""
        return bool(self.t[0] <= t <= self.t[-1])

    def state(self, t: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Position (2,) and velocity (2,) at time t (velocity of the current leg; 0 when standing)."""
        x = float(np.interp(t, self.t, self.xy[:, 0]))
        y = float(np.interp(t, self.t, self.xy[:, 1]))
        k = int(np.searchsorted(self.t, t, side="right")) - 1
        k = min(max(k, 0), len(self.t) - 2)
        dt = self.t[k + 1] - self.t[k]
        v = (self.xy[k + 1] - self.xy[k]) / dt if dt > 0 else np.zeros(2)
        return np.array([x, y]), np.asarray(v, dtype=np.float64)


def build_path(wid: int, spec: Walker, end_s: float, rng: np.random.Generator) -> WalkerPath:
    """Keyframes of one walker up to ``end_s`` (random parts drawn from ``rng``)."""
    pts: list[NDArray[np.float64]] = []
    pause_after: list[float] = []
    wps = [np.asarray(w, dtype=np.float64) for w in spec.waypoints]
    explicit = {p.at: p.seconds for p in spec.pauses}
    if spec.random_duration_s > 0:
        x0, x1, y0, y1 = spec.area
        pts.append(wps[0])
        pause_after.append(explicit.get(0, 0.0))
        t_est = 0.0
        while t_est < spec.random_duration_s:
            for _ in range(50):
                cand = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])
                if np.hypot(*(cand - pts[-1])) >= spec.min_leg_m:
                    break
            t_est += float(np.hypot(*(cand - pts[-1]))) / spec.speed
            pts.append(cand)
            pz = rng.uniform(*spec.random_pause_s) if rng.random() < spec.random_pause_prob else 0.0
            t_est += pz
            pause_after.append(pz)
        for i, w in enumerate(wps[1:], start=1):
            pts.append(w)
            pause_after.append(explicit.get(i, 0.0))
    else:
        for i, w in enumerate(wps):
            pts.append(w)
            pause_after.append(explicit.get(i, 0.0))
    times = [spec.start_s]
    xys = [pts[0]]
    if pause_after[0] > 0:
        times.append(times[-1] + pause_after[0])
        xys.append(pts[0])
    idx = list(range(1, len(pts)))
    order = idx
    while True:
        for i in order:
            leg = float(np.hypot(*(pts[i] - xys[-1])))
            if leg > 1e-9:
                sp = spec.speed * (1.0 + rng.uniform(-spec.speed_jitter, spec.speed_jitter))
                times.append(times[-1] + leg / sp)
                xys.append(pts[i])
            if pause_after[i] > 0:
                times.append(times[-1] + pause_after[i])
                xys.append(pts[i])
            if times[-1] > end_s:
                break
        if not spec.repeat or times[-1] > end_s or len(pts) < 2:
            break
        order = list(range(len(pts) - 2, -1, -1)) if order == idx else idx
    if len(times) == 1:
        times.append(end_s)
        xys.append(pts[0])
    return WalkerPath(wid, np.asarray(times), np.asarray(xys), spec)


def build_paths(scene: Scene, end_s: float, rng: np.random.Generator) -> list[WalkerPath]:
    """Paths of all walkers of the scene up to ``end_s``, ids 1..

    - ``trajectories`` set: the recorded people of the file (`replay_paths`);
    - ``motion = "social"``: the scripted walkers (scene order) then the flow's arrivals (time
      order), integrated together by `pipeline.sim.walkers.simulate_walkers`, box edges as
      obstacles;
    - ``motion = "schedule"``: the piecewise-linear paths of `build_path` (kept apart by
      `separate_paths` when ``min_separation_m`` is set).
    """
    traj = scene.trajectories_path()
    if traj is not None:
        from pipeline.sim.realmotion import read_trajectories

        return replay_paths(read_trajectories(traj))
    if scene.motion == "schedule":
        paths = [build_path(i + 1, w, end_s, rng) for i, w in enumerate(scene.walkers)]
        if scene.min_separation_m > 0.0:
            paths = separate_paths(paths, scene.min_separation_m, end_s)
        return paths
    specs: list[Walker] = []
    plans: list[Plan] = []
    for w in scene.walkers:
        specs.append(w)
        plans.append(walker_plan(w, end_s, rng))
    if scene.flow is not None:
        for pl in flow_plans(scene.flow, end_s, rng, queue_base=0):
            first = pl.goals[0] if pl.goals else Goal(pl.start[0], pl.start[1])
            specs.append(Walker(name=f"flow{len(specs) + 1}", start_s=pl.start_s, waypoints=[pl.start, (first.x, first.y)], speed=pl.speed))
            plans.append(pl)
    segs: list[list[float]] = []  # walls are the room's edges (with doors in them): boxes only
    for b in scene.boxes:
        segs.extend([f.p0[0], f.p0[1], f.p1[0], f.p1[1]] for f in b.faces())
    obst = np.asarray(segs, dtype=np.float64).reshape(-1, 4)
    res = simulate_walkers(plans, end_s, scene.walker_model, rng, obst)
    return [WalkerPath(i + 1, t, xy, sp) for i, ((t, xy), sp) in enumerate(zip(res, specs, strict=True))]


def _in_view(p: NDArray[np.float64]) -> bool:
    return bool(-3.0 <= p[0] <= 3.0 and 0.1 <= p[1] <= 3.6)


def walker_plan(spec: Walker, end_s: float, rng: np.random.Generator) -> Plan:
    """A scripted walker as goals for the social model: its waypoints after the first (pass-by
    goals, stops where a pause is given), the random part's points of ``area`` (at least
    ``min_leg_m`` apart, stops with probability ``random_pause_prob``), back and forth with
    ``repeat``. A last waypoint outside the field of view is an exit (the walker leaves)."""
    wps = [np.asarray(w, dtype=np.float64) for w in spec.waypoints]
    pauses = {p.at: p.seconds for p in spec.pauses}
    speed = spec.speed * (1.0 + rng.uniform(-spec.speed_jitter, spec.speed_jitter))
    goals: list[Goal] = []
    if pauses.get(0, 0.0) > 0:
        goals.append(Goal(float(wps[0][0]), float(wps[0][1]), "stop", pauses[0]))
    last = wps[0]
    if spec.random_duration_s > 0:
        x0, x1, y0, y1 = spec.area
        t_est = 0.0
        while t_est < spec.random_duration_s:
            for _ in range(50):
                cand = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])
                if np.hypot(*(cand - last)) >= spec.min_leg_m:
                    break
            t_est += float(np.hypot(*(cand - last))) / speed + 1.0
            pz = rng.uniform(*spec.random_pause_s) if rng.random() < spec.random_pause_prob else 0.0
            t_est += pz
            goals.append(Goal(float(cand[0]), float(cand[1]), "stop" if pz > 0 else "pass", pz))
            last = cand
    seq = list(range(1, len(wps)))
    t_est = 0.0
    fwd = True
    while True:
        for i in seq:
            pz = pauses.get(i, 0.0)
            goals.append(Goal(float(wps[i][0]), float(wps[i][1]), "stop" if pz > 0 else "pass", pz))
            t_est += float(np.hypot(*(wps[i] - last))) / speed + pz
            last = wps[i]
        if not spec.repeat or t_est > end_s + spec.start_s or len(wps) < 2:
            break
        fwd = not fwd
        seq = list(range(len(wps) - 2, -1, -1)) if not fwd else list(range(1, len(wps)))
    if goals and not spec.repeat and not _in_view(np.array([goals[-1].x, goals[-1].y])):
        g = goals[-1]
        goals[-1] = Goal(g.x, g.y, "exit")
    return Plan(spec.start_s, (float(wps[0][0]), float(wps[0][1])), speed, tuple(goals))


def replay_paths(tracks: list[Any]) -> list[WalkerPath]:
    """Walker paths of recorded tracks (`pipeline.sim.realmotion.Track`: id, t (n,), xy (n, 2)):
    positions interpolated linearly between the samples, the person present from the first
    to the last sample (a single sample: present for that instant only)."""
    out = []
    for tr in tracks:
        t, xy = np.asarray(tr.t, dtype=np.float64), np.asarray(tr.xy, dtype=np.float64)
        if t.size == 1:
            t = np.array([t[0], t[0] + 1e-6])
            xy = np.concatenate([xy, xy])
        spec = Walker(name=f"track{tr.id}", start_s=max(0.0, float(t[0])), waypoints=[tuple(xy[0]), tuple(xy[-1])])
        out.append(WalkerPath(int(tr.id), t, xy, spec))
    return out


def separate_paths(
    paths: list[WalkerPath],
    min_sep_m: float,
    end_s: float,
    dt: float = 0.05,
    horizon_s: float = 1.5,
    catch_up: float = 1.2,
) -> list[WalkerPath]:
    """The walkers' paths re-simulated every ``dt`` s so that no two come closer than
    ``min_sep_m`` (m, centre to centre). Deterministic (no randomness).

    Each walker wants to be at its own scheduled position (the input path at the same time)
    and heads for it at up to ``catch_up`` x its speed, so a detour is made up and the
    schedule (waypoints, pauses) is kept. Every step, in id order, it picks from its wanted
    velocity turned by up to +-90 degrees and slowed down to a stop the one closest to the
    wanted velocity that keeps ``min_sep_m`` from every other walker over the next
    ``horizon_s`` seconds (the others moving on at their last velocity; walkers that already
    moved this step at their new one); with none free, the one that keeps the largest
    clearance. Turning right is tried before left (people keep to one side). Any overlap left
    is pushed apart along the line between the two, a standing walker yielding a quarter as
    much as a moving one. Output paths have a keyframe every ``dt`` over each walker's own
    active interval (same start and end times).
    """
    if not paths:
        return paths
    t0 = min(float(p.t[0]) for p in paths)
    t1 = min(end_s, max(float(p.t[-1]) for p in paths))
    n_steps = int(np.floor((t1 - t0) / dt + 1e-9)) + 1
    times = t0 + dt * np.arange(n_steps)
    n = len(paths)
    starts = np.array([float(p.t[0]) for p in paths])
    ends = np.array([float(p.t[-1]) for p in paths])
    vmax = np.array([catch_up * p.spec.speed * (1.0 + p.spec.speed_jitter) for p in paths])
    want = np.stack(
        [np.stack([np.interp(times, p.t, p.xy[:, 0]), np.interp(times, p.t, p.xy[:, 1])], axis=1) for p in paths]
    )  # (n, K, 2) scheduled positions
    q = np.zeros((n, n_steps, 2))
    q[:, 0] = want[:, 0]
    vel = np.zeros((n, 2))
    # candidate turns (right first: negative angles turn clockwise) and speed factors
    angles = np.deg2rad([0, -15, 15, -30, 30, -45, 45, -60, 60, -90, 90])
    scales = np.array([1.0, 0.75, 0.5, 0.25])
    cand_a = np.repeat(angles, scales.size)
    cand_s = np.tile(scales, angles.size)
    ca, sa = np.cos(cand_a), np.sin(cand_a)
    n_h = max(1, int(round(horizon_s / dt / 5)))
    tau = np.linspace(horizon_s / n_h, horizon_s, n_h)  # look-ahead times (H,)
    # deviation cost: how far the candidate is from the wanted velocity, per unit speed
    dev_cost = (1.0 - cand_s * ca) ** 2 + (cand_s * sa) ** 2
    for k in range(1, n_steps):
        act = (starts <= times[k] + 1e-9) & (ends >= times[k] - 1e-9)
        prev = q[:, k - 1]
        first = act & (starts > times[k - 1] + 1e-9)
        v = (want[:, k] - prev) / dt
        sp = np.hypot(v[:, 0], v[:, 1])
        over = sp > vmax
        v[over] *= (vmax[over] / sp[over])[:, None]
        sched_v = (want[:, k] - want[:, k - 1]) / dt
        moving = np.hypot(sched_v[:, 0], sched_v[:, 1]) > 0.05
        cur = prev.copy()
        new_vel = np.zeros((n, 2))
        idx = np.flatnonzero(act & ~first)
        done = np.zeros(n, dtype=bool)
        for i in idx.tolist():
            others = idx[idx != i]
            vi = v[i]
            if others.size:
                # others' positions over the horizon: moved ones at their new velocity from
                # their new position, the rest at their last velocity from where they were
                o_pos = np.where(done[others, None], cur[others], prev[others])
                o_vel = np.where(done[others, None], new_vel[others], vel[others])
                cv = np.stack([cand_s * (ca * vi[0] - sa * vi[1]), cand_s * (sa * vi[0] + ca * vi[1])], axis=1)
                rel0 = prev[i][None, None, :] - o_pos[None, :, :]  # (1, M, 2)
                relv = cv[:, None, :] - o_vel[None, :, :]  # (C, M, 2)
                pos = rel0[:, :, None, :] + relv[:, :, None, :] * tau[None, None, :, None]  # (C, M, H, 2)
                clear = np.hypot(pos[..., 0], pos[..., 1]).min(axis=(1, 2))  # (C,)
                now = np.hypot(rel0[0, :, 0], rel0[0, :, 1])
                # only walkers that are (or would get) close matter; being already closer than
                # min_sep_m, moving apart counts as free
                ok = clear >= np.minimum(min_sep_m, now.min()) - 1e-9
                if float(np.hypot(vi[0], vi[1])) < 1e-9:
                    pick = 0
                elif ok.any():
                    pick = int(np.flatnonzero(ok)[np.argmin(dev_cost[ok])])
                else:
                    pick = int(np.argmax(clear - 1e-3 * dev_cost))
                vi = cv[pick]
            new_vel[i] = vi
            cur[i] = prev[i] + vi * dt
            done[i] = True
        cur[first] = want[first, k]
        w = np.where(moving, 1.0, 0.25)
        for _ in range(3):
            for a in range(idx.size):
                i = idx[a]
                for j in idx[a + 1 :]:
                    d = cur[i] - cur[j]
                    r = float(np.hypot(d[0], d[1]))
                    if r >= min_sep_m:
                        continue
                    u = d / r if r > 1e-9 else np.array([1.0, 0.0])
                    deficit = min_sep_m - r
                    cur[i] += u * deficit * w[i] / (w[i] + w[j])
                    cur[j] -= u * deficit * w[j] / (w[i] + w[j])
        vel = np.where(act[:, None], (cur - prev) / dt, 0.0)
        vel[first] = 0.0
        q[:, k] = np.where(act[:, None], cur, want[:, k])
    out: list[WalkerPath] = []
    for i, p in enumerate(paths):
        if starts[i] >= t1 - 1e-9:  # never active before the end: nothing to separate
            out.append(p)
            continue
        sel = (times >= starts[i] - 1e-9) & (times <= ends[i] + 1e-9)
        tt = times[sel]
        xy = q[i, sel]
        if tt.size == 0 or tt[-1] < ends[i] - 1e-9:
            last = np.array([[np.interp(ends[i], p.t, p.xy[:, 0]), np.interp(ends[i], p.t, p.xy[:, 1])]])
            tt = np.append(tt, ends[i])
            xy = np.concatenate([xy, xy[-1:] if xy.size else last])
        if tt.size == 1:
            tt = np.append(tt, tt[0] + dt)
            xy = np.concatenate([xy, xy])
        out.append(WalkerPath(p.id, tt, xy, p.spec))
    return out
