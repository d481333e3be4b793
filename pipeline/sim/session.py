"""Scene simulation: static echoes, walkers' bodies and ghosts, shadowing, per-frame rendering,
and writing a session folder (frames/, ground_truth.csv, session.json, optional labels/).
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from datetime import datetime, timedelta
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pipeline.config import SensorConfig
from pipeline.frames import encode_png, sensor_name
from pipeline.sim.bodies import (
    N_PARTS,
    N_TORSO,
    _slant,
    blocked_by_circles,
    blocked_by_segments,
    body_points,
    mirror_point,
)
from pipeline.sim.physics import PhysicsParams, absorption, spreading
from pipeline.sim.render import (
    LABEL_GHOST,
    LABEL_NOISE,
    LABEL_PEDESTRIAN_OFFSET,
    LABEL_SPLASH,
    LABEL_STATIC,
    Echoes,
    FixedEchoes,
    Renderer,
    field_from,
    fix_echoes,
)
from pipeline.sim.scenes import Face, Scene, WalkerPath, build_paths

__all__ = [
    "N_PARTS",
    "SceneSimulator",
    "blocked_by_circles",
    "blocked_by_segments",
    "body_points",
    "mirror_point",
    "simulate_session",
]

SIMULATOR_VERSION = "2.0"
GT_COLUMNS: tuple[str, ...] = ("frame", "t", "id", "x", "y", "vx", "vy", "visible")
DEFAULT_START = datetime(2025, 6, 1, 12, 0, 0)

Arr = NDArray[np.float64]


@dataclass(frozen=True)
class GroundTruth:
    """One pedestrian in one frame: body centre (m), velocity (m/s), echo visible in the frame."""

    frame: int
    t: float
    id: int
    x: float
    y: float
    vx: float
    vy: float
    visible: bool


@dataclass(frozen=True)
class RenderedFrame:
    """One simulated frame: image (H, W) uint8, label mask (H, W) uint8, ground truth rows."""

    index: int
    t: float
    image: NDArray[np.uint8]
    labels: NDArray[np.uint8]
    truth: tuple[GroundTruth, ...]


# ----------------------------------------------------------------------------- static scene


@dataclass(frozen=True)
class StaticScene:
    """Static echoes of a scene (fixed for a session) and the occluding segments."""

    x: Arr
    y: Arr
    owner: NDArray[np.int64]
    fixed: FixedEchoes
    ghosts: FixedEchoes  # floor-bounce copies of the static echoes (label ghost)
    ghost_src: NDArray[np.int64]  # index of the static echo each ghost copies (for shadowing)
    segments: Arr  # (E, 4) occluding box edges
    segment_owner: NDArray[np.int64]
    mirrors: tuple[Face, ...]


def _face_echoes(face: Face, owner: int, centre: tuple[float, float] | None, prm: PhysicsParams, hs: float, rng: np.random.Generator) -> tuple[list[float], list[float], list[float], list[float], list[float]]:
    """Echoes of one face: (x, y, height, strength, spreading exponent) lists; [] when back-facing."""
    p0, p1 = np.asarray(face.p0, float), np.asarray(face.p1, float)
    e = p1 - p0
    length = float(np.hypot(*e))
    xs: list[float] = []
    ys: list[float] = []
    hs_: list[float] = []
    st: list[float] = []
    ex: list[float] = []
    if length < 1e-6:
        return xs, ys, hs_, st, ex
    e = e / length
    n = np.array([-e[1], e[0]])
    mid = 0.5 * (p0 + p1)
    if centre is not None:
        out = mid - np.asarray(centre)
        if float(np.dot(n, out)) < 0:
            n = -n
        if float(np.dot(n, -mid)) <= 0:  # faces away from the sensor: not lit
            return xs, ys, hs_, st, ex
    elif float(np.dot(n, -mid)) < 0:
        n = -n
    h_face = hs if face.height[0] <= hs <= face.height[1] else float(np.clip(hs, *face.height))
    h_scale = 1.0 if face.height[0] <= hs <= face.height[1] else 0.4
    # specular image-source echo at the foot of the perpendicular
    tfoot = float(np.dot(-p0, e))
    if 0.0 <= tfoot <= length and face.specular > 0:
        # a real face is not flat to lambda/4: the specular zone breaks into a few glints
        offs = rng.normal(0.0, prm.glint_spread_m, prm.glint_points)
        offs[0] = 0.0
        depth = rng.normal(0.0, 0.01, prm.glint_points)
        wts = np.concatenate([[1.0], rng.uniform(0.4, 0.8, prm.glint_points - 1)])
        for o, dz, wt in zip(offs, depth, wts, strict=True):
            f = p0 + float(np.clip(tfoot + o, 0.0, length)) * e + dz * n
            xs.append(float(f[0]))
            ys.append(float(f[1]))
            hs_.append(h_face)
            st.append(face.specular * h_scale * 0.5 * float(wt) / math.sqrt(prm.glint_points))
            ex.append(1.0)
    # rough facets (Lambert-like lobe around the normal)
    if face.diffuse > 0:
        nf = max(1, int(length / prm.facet_spacing_m))
        ts = (np.arange(nf) + rng.uniform(0.2, 0.8, nf)) * (length / nf)
        for tt in ts:
            q = p0 + tt * e
            d = -q / max(float(np.hypot(*q)), 1e-6)
            c = max(0.0, float(np.dot(d, n)))
            w = face.diffuse * (c**prm.facet_lobe_exponent) * math.sqrt(length / nf) * rng.uniform(0.5, 1.5)
            if w > 1e-4:
                xs.append(float(q[0]))
                ys.append(float(q[1]))
                hs_.append(h_face)
                st.append(w)
                ex.append(1.5)
    for q in (p0, p1):
        if face.edge_glint > 0:
            xs.append(float(q[0]))
            ys.append(float(q[1]))
            hs_.append(h_face)
            st.append(face.edge_glint * 0.5)  # each corner is shared by two faces
            ex.append(2.0)
    return xs, ys, hs_, st, ex


def build_static(scene: Scene, sensor: SensorConfig, renderer: Renderer, rng: np.random.Generator) -> StaticScene:
    """All static echoes of the scene with fixed random phases, shadowed by boxes, PSFs precomputed."""
    prm = scene.physics
    hs = sensor.sensor_height_m
    X: list[float] = []
    Y: list[float] = []
    H: list[float] = []
    S: list[float] = []
    E: list[float] = []
    OW: list[int] = []

    def add(parts: tuple[list[float], list[float], list[float], list[float], list[float]], owner: int) -> None:
        X.extend(parts[0])
        Y.extend(parts[1])
        H.extend(parts[2])
        S.extend(parts[3])
        E.extend(parts[4])
        OW.extend([owner] * len(parts[0]))

    mirrors: list[Face] = []
    for wall in scene.walls:
        add(_face_echoes(wall, -1, None, prm, hs, rng), -1)
        if wall.mirror > 0:
            mirrors.append(wall)
    segs: list[list[float]] = []
    seg_owner: list[int] = []
    for bi, box in enumerate(scene.boxes):
        for face in box.faces():
            add(_face_echoes(face, bi, box.center, prm, hs, rng), bi)
            if box.occludes:
                segs.append([face.p0[0], face.p0[1], face.p1[0], face.p1[1]])
                seg_owner.append(bi)
            if face.mirror > 0:
                mirrors.append(face)
        for gx, gy, gs in box.glints:
            add(([gx], [gy], [hs], [gs], [2.0]), bi)
    for ref in scene.reflectors:
        add(([ref.at[0]], [ref.at[1]], [ref.height], [ref.strength], [2.0 if ref.shape == "point" else 1.5]), -2)
    for cl in scene.clutter:
        x0, x1, y0, y1 = cl.area
        n = cl.count
        lay = np.random.default_rng(cl.layout_seed)  # the scene's fixed layout, not the session's draw
        add((
            lay.uniform(x0, x1, n).tolist(), lay.uniform(y0, y1, n).tolist(), lay.uniform(*cl.height, n).tolist(),
            lay.uniform(*cl.strength, n).tolist(), [2.0 if cl.shape == "point" else 1.5] * n,
        ), -3)
    x, y, h = np.asarray(X), np.asarray(Y), np.asarray(H)
    owner = np.asarray(OW, dtype=np.int64)
    seg = np.asarray(segs, dtype=np.float64).reshape(-1, 4)
    sego = np.asarray(seg_owner, dtype=np.int64)
    r = _slant(x, y, h, hs)
    amp = np.asarray(S) * spreading(r, np.asarray(E)) * absorption(r, prm)
    # only echoes in front of the sensor (y > 0) inside the polar grid
    keep = (y > 0.0) & (r >= renderer.grid.r[0] - 0.2) & (r <= renderer.grid.r[-1])
    amp = np.where(blocked_by_segments(x, y, owner, seg, sego), amp * prm.shadow_factor, amp)
    theta = np.arctan2(x, y)
    phase = rng.uniform(0.0, 2 * math.pi, x.size)
    sel = np.flatnonzero(keep)
    fixed = fix_echoes(r[sel], theta[sel], amp[sel], phase[sel], renderer.grid, prm)
    # floor bounce: sensor -> floor -> object -> sensor (and back), slightly behind in range
    rd, hh = r[sel], h[sel]
    rb = np.sqrt(x[sel] ** 2 + y[sel] ** 2 + (hh + hs) ** 2)
    rmix = 0.5 * (rd + rb)
    fr = prm.floor_reflection
    g_r = np.concatenate([rmix, rb])
    g_amp = np.concatenate([amp[sel] * 1.4 * fr * (rd / rmix) ** 1.5, amp[sel] * fr * fr * (rd / rb) ** 1.5])
    g_ph = rng.uniform(0.0, 2 * math.pi, g_r.size)
    ghosts = fix_echoes(g_r, np.concatenate([theta[sel], theta[sel]]), g_amp, g_ph, renderer.grid, prm)
    src = np.concatenate([np.arange(sel.size), np.arange(sel.size)]).astype(np.int64)
    return StaticScene(x[sel], y[sel], owner[sel], fixed, ghosts, src, seg, sego, tuple(mirrors))


@dataclass
class SimState:
    """Mutable per-session state: phases of standing walkers' echoes."""

    phases: dict[int, Arr] = field(default_factory=dict)


class SceneSimulator:
    """Renders a scene frame by frame (thin stateful wrapper; randomness from the rng given)."""

    def __init__(
        self,
        scene: Scene,
        sensor: SensorConfig,
        seconds: float,
        rng: np.random.Generator,
        renderer: Renderer | None = None,
        paths: list[WalkerPath] | None = None,
    ):
        self.scene = scene
        self.sensor = sensor
        self.prm = scene.physics
        self.rng = rng
        self.renderer = renderer if renderer is not None else Renderer(sensor, scene.physics)
        self.static = build_static(scene, sensor, self.renderer, rng)
        # walkers: given paths (e.g. replayed recordings), else the scene's own
        self.paths: list[WalkerPath] = paths if paths is not None else build_paths(scene, seconds + 1.0, rng)
        self.gait0 = rng.uniform(0, 2 * math.pi, len(self.paths))
        g = self.renderer.grid
        self.splash_phase = np.exp(1j * np.cumsum(rng.normal(0, 0.3, g.theta.size)))
        prof_r = np.exp(-np.clip(g.r - g.r[0], 0, None) / self.prm.splash_length_m)
        prof_t = np.cos(g.theta) ** 6
        self.splash_base = (self.prm.splash_level * prof_r[:, None] * prof_t[None, :]).astype(np.complex64) * self.splash_phase[None, :].astype(np.complex64)
        self.state = SimState()
        # static echoes share a phase jitter per cluster (object x 20 deg of azimuth): the
        # cluster fields are precomputed once, a frame only mixes them
        st = self.static
        key_s = self._keys(st.fixed, st.owner)
        key_g = self._keys(st.ghosts, st.owner[st.ghost_src])
        self.cluster_keys = np.unique(np.concatenate([key_s, key_g]))
        self.cl_s, self.f_s = self._clusters(st.fixed, key_s, self.cluster_keys)
        self.cl_g, self.f_g = self._clusters(st.ghosts, key_g, self.cluster_keys)

    @staticmethod
    def _keys(fx: FixedEchoes, owner: NDArray[np.int64]) -> NDArray[np.int64]:
        az_bin = np.floor(np.rad2deg(fx.az) / 20.0).astype(np.int64)
        return np.asarray((owner + 10) * 100 + az_bin + 50, dtype=np.int64)

    @staticmethod
    def _clusters(fx: FixedEchoes, keys: NDArray[np.int64], uniq: NDArray[np.int64]) -> tuple[NDArray[np.int64], NDArray[np.complex64]]:
        cl = np.searchsorted(uniq, keys)
        fields = np.zeros((uniq.size, fx.rpsf.shape[0], fx.apsf.shape[1]), np.complex64)
        base = fx.amp * np.exp(1j * fx.phase)
        for c in np.unique(cl):
            sel = np.flatnonzero(cl == c)
            fields[c] = field_from(fx.rpsf[:, sel], fx.apsf[sel], base[sel])
        return cl.astype(np.int64), fields

    def _static_field(self, fx: FixedEchoes, cl: NDArray[np.int64], fields: NDArray[np.complex64], shadowed: NDArray[np.bool_], w: NDArray[np.complex64]) -> NDArray[np.complex64]:
        prm = self.prm
        out = np.tensordot(w, fields, axes=(0, 0)).astype(np.complex64)
        idx = np.flatnonzero(shadowed)
        if idx.size:
            a = -(1.0 - prm.shadow_factor) * fx.amp[idx] * np.exp(1j * fx.phase[idx]) * w[cl[idx]]
            out += field_from(fx.rpsf[:, idx], fx.apsf[idx], a)
        return out

    # -- per frame ---------------------------------------------------------------------------
    def _walker_echoes(self, t: float) -> tuple[list[tuple[int, Echoes]], list[GroundTruth], Arr, Arr, Arr, NDArray[np.int64]]:
        prm, hs, rng = self.prm, self.sensor.sensor_height_m, self.rng
        active = [p for p in self.paths if p.active(t)]
        states = [p.state(t) for p in active]
        cx = np.asarray([s[0][0] for s in states])
        cy = np.asarray([s[0][1] for s in states])
        crad = np.asarray([p.spec.torso_radius + 0.04 for p in active])
        cown = np.asarray([p.id for p in active], dtype=np.int64)
        out: list[tuple[int, Echoes]] = []
        truth: list[GroundTruth] = []
        n_m = len(self.static.mirrors)
        for path, (c, v) in zip(active, states, strict=True):
            px, py, kind, w = body_points(c, v, t, path.spec.torso_radius, float(self.gait0[path.id - 1]))
            h = np.where(kind == 0, prm.torso_height_m, prm.leg_height_m)
            strength = np.where(kind == 0, prm.torso_strength, prm.leg_strength) * w * path.spec.reflectivity
            fl = prm.amplitude_fluct_db / 8.686
            strength = strength * np.exp(rng.normal(0.0, fl, strength.size))
            rd = _slant(px, py, h, hs)
            rb = np.sqrt(px**2 + py**2 + (h + hs) ** 2)
            base = strength * spreading(rd, 1.5) * absorption(rd, prm)
            own = np.full(px.size, path.id, dtype=np.int64)
            shadow = blocked_by_circles(px, py, own, cx, cy, crad, cown) | blocked_by_segments(px, py, own + 1000, self.static.segments, self.static.segment_owner)
            base = np.where(shadow, base * prm.shadow_factor, base)
            theta = np.arctan2(px, py)
            # echoes: direct, floor (mixed), floor (double), mirror ghosts per mirror face (3 paths)
            n_ph = 3 * N_PARTS + 3 * n_m
            speed = float(np.hypot(*v))
            prev = self.state.phases.get(path.id)
            if speed < 0.05 and prev is not None and prev.size == n_ph:
                ph = prev + rng.normal(0.0, prm.standing_phase_jitter_rad, n_ph)
            else:
                ph = rng.uniform(0.0, 2 * math.pi, n_ph)
            self.state.phases[path.id] = ph
            fr = prm.floor_reflection
            r_mix = 0.5 * (rd + rb)
            direct = Echoes(rd, theta, base * np.exp(1j * ph[:N_PARTS]), np.full(N_PARTS, LABEL_PEDESTRIAN_OFFSET + path.id))
            floor_e = Echoes(
                np.concatenate([r_mix, rb]),
                np.concatenate([theta, theta]),
                np.concatenate([base * 1.4 * fr * (rd / r_mix) ** 1.5, base * fr * fr * (rd / rb) ** 1.5]) * np.exp(1j * ph[N_PARTS : 3 * N_PARTS]),
                np.full(2 * N_PARTS, LABEL_GHOST),
            )
            out.append((LABEL_PEDESTRIAN_OFFSET + path.id, direct))
            out.append((LABEL_GHOST, floor_e))
            # mirror ghosts of the body (one aggregate echo at the torso's near surface)
            a_t = float(np.sqrt(np.sum(base[:N_TORSO] ** 2)))
            tx, ty = float(px[N_TORSO // 2]), float(py[N_TORSO // 2])
            rt = float(rd[N_TORSO // 2])
            gr: list[float] = []
            gt_: list[float] = []
            ga: list[complex] = []
            for mi, face in enumerate(self.static.mirrors):
                img = mirror_point(tx, ty, face)
                if img is None:
                    continue
                ri = float(np.sqrt(img[0] ** 2 + img[1] ** 2 + (prm.torso_height_m - hs) ** 2))
                th_i = math.atan2(img[0], img[1])
                rmix = 0.5 * (rt + ri)
                a_mix = a_t * face.mirror * (rt / rmix) ** 1.5 * float(absorption(np.asarray(rmix), prm) / absorption(np.asarray(rt), prm))
                a_img = a_t * face.mirror**2 * (rt / ri) ** 1.5 * float(absorption(np.asarray(ri), prm) / absorption(np.asarray(rt), prm))
                j = 3 * N_PARTS + 3 * mi
                gr += [rmix, rmix, ri]
                gt_ += [th_i, math.atan2(tx, ty), th_i]
                ga += [a_mix * np.exp(1j * ph[j]), a_mix * np.exp(1j * ph[j + 1]), a_img * np.exp(1j * ph[j + 2])]
            if gr:
                out.append((LABEL_GHOST, Echoes(np.asarray(gr), np.asarray(gt_), np.asarray(ga, dtype=np.complex128), np.full(len(gr), LABEL_GHOST))))
            truth.append(GroundTruth(0, t, path.id, float(c[0]), float(c[1]), float(v[0]), float(v[1]), False))
        return out, truth, cx, cy, crad, cown

    def render(self, index: int, t: float) -> RenderedFrame:
        """Render the frame at time t (seconds from the session start)."""
        prm, rng, ren = self.prm, self.rng, self.renderer
        groups, truth, cx, cy, crad, cown = self._walker_echoes(t)
        st = self.static
        # static field: fixed phases with a little jitter, shadowed by walkers standing in front
        sh = blocked_by_circles(st.x, st.y, np.full(st.x.size, -5, dtype=np.int64), cx, cy, crad, cown)
        # one phase jitter per cluster, shared by an object's direct echoes and floor ghosts
        w = np.exp(1j * rng.normal(0.0, prm.static_phase_jitter_rad, self.cluster_keys.size)).astype(np.complex64)
        f_static = self._static_field(st.fixed, self.cl_s, self.f_s, sh, w)
        f_sghost = self._static_field(st.ghosts, self.cl_g, self.f_g, sh[st.ghost_src], w)
        fields: list[NDArray[np.complex64]] = [f_static, f_sghost]
        labels: list[int] = [LABEL_STATIC, LABEL_GHOST]
        # per-frame echoes grouped by label
        ghost_parts = [e for lab, e in groups if lab == LABEL_GHOST]
        ped_parts = [(lab, e) for lab, e in groups if lab != LABEL_GHOST]
        order = [e for _, e in ped_parts] + ghost_parts
        if order:
            allx = Echoes.concat(order)
            rp, ap = ren.dynamic_field(allx)
            start = 0
            for lab, e in ped_parts:
                sl = slice(start, start + e.r.size)
                fields.append(field_from(rp[:, sl], ap[sl], e.amp))
                labels.append(lab)
                start += e.r.size
            if ghost_parts:
                sl = slice(start, allx.r.size)
                fields.append(field_from(rp[:, sl], ap[sl], allx.amp[sl]))
                labels.append(LABEL_GHOST)
        g = ren.grid
        fl = math.exp(rng.normal(0.0, prm.splash_fluct_db / 8.686))
        fields.append((self.splash_base * np.complex64(fl)).astype(np.complex64))
        labels.append(LABEL_SPLASH)
        nz = rng.standard_normal((2, g.r.size, g.theta.size), dtype=np.float32) * np.float32(prm.noise_level)
        noise = np.empty((g.r.size, g.theta.size), np.complex64)
        noise.real = nz[0]
        noise.imag = nz[1]
        fields.append(noise)
        labels.append(LABEL_NOISE)
        total = fields[0].copy()
        best = fields[0].real ** 2 + fields[0].imag ** 2
        best_lab = np.full(best.shape, labels[0], np.uint8)
        for f, lab_code in zip(fields[1:], labels[1:], strict=True):
            total += f
            pw = f.real**2 + f.imag**2
            m = pw > best
            best = np.where(m, pw, best)
            best_lab[m] = lab_code
        img, lab_img, _disp = ren.display(total, best_lab)
        counts = np.bincount(lab_img.ravel(), minlength=256)
        rows = []
        for gt in truth:
            vis = bool(counts[LABEL_PEDESTRIAN_OFFSET + gt.id] >= prm.visible_min_pixels)
            rows.append(GroundTruth(index, t, gt.id, gt.x, gt.y, gt.vx, gt.vy, vis))
        return RenderedFrame(index, t, img, lab_img, tuple(rows))


# ----------------------------------------------------------------------------- session files


def frame_times(n: int, sensor: SensorConfig, jitter_ms: int, rng: np.random.Generator) -> list[timedelta]:
    """Offsets of n frames from the start: nominal 1/rate steps plus integer-ms jitter (first frame 0)."""
    step_ms = int(round(1000.0 / sensor.frame_rate_hz))
    out = []
    for i in range(n):
        j = int(rng.integers(-jitter_ms, jitter_ms + 1)) if (jitter_ms > 0 and i > 0) else 0
        out.append(timedelta(milliseconds=i * step_ms + j))
    return out


def frame_count(seconds: float, sensor: SensorConfig) -> int:
    """Frames in a simulated session of ``seconds`` (rounded to whole frames)."""
    return int(round(seconds * sensor.frame_rate_hz))


def simulate_session(
    scene: Scene,
    seconds: float,
    seed: int,
    out_dir: str | Path,
    sensor: SensorConfig | None = None,
    label_masks: bool = False,
    start: datetime = DEFAULT_START,
    jitter_ms: int = 2,
    only_first: int | None = None,
    trajectories: str | Path | None = None,
) -> dict[str, Any]:
    """Render a whole session into ``out_dir`` and return its session.json dict.

    Writes ``frames/[YYYY-MM-DD HH-MM-SS-mmm].png``, ``ground_truth.csv``, ``session.json`` and,
    with ``label_masks``, ``labels/<same name>.png`` (0 background, 1 noise, 2 static, 3 ghost,
    4 near-field splash, 10 + id pedestrian). ``only_first`` renders just the first frames of
    the same session (to check a long session without rendering all of it). ``trajectories``
    (a ``t,id,x,y`` CSV, `pipeline.sim.realmotion.read_trajectories`) replaces the scene's
    walkers by the recorded people; the scene gives the static structure.
    """
    cfg = sensor or SensorConfig.model_validate({})
    n = frame_count(seconds, cfg)
    if n < 1:
        raise ValueError(f"seconds = {seconds:g} gives no frame at {cfg.frame_rate_hz:g} Hz")
    rng = np.random.default_rng(seed)
    offsets = frame_times(n, cfg, jitter_ms, rng)
    paths = None
    if trajectories is not None:
        from pipeline.sim.realmotion import read_trajectories
        from pipeline.sim.scenes import replay_paths

        paths = replay_paths(read_trajectories(trajectories))
    sim = SceneSimulator(scene, cfg, seconds, rng, paths=paths)
    out = Path(out_dir)
    frames_dir = out / "frames"
    frames_dir.mkdir(parents=True, exist_ok=True)
    for old in frames_dir.glob("*.png"):
        old.unlink()
    labels_dir = out / "labels"
    if label_masks:
        labels_dir.mkdir(parents=True, exist_ok=True)
        for old in labels_dir.glob("*.png"):
            old.unlink()
    gt_rows: list[GroundTruth] = []
    visible = 0
    for i, off in enumerate(offsets):
        if only_first is not None and i >= only_first:
            break
        t = off.total_seconds()
        fr = sim.render(i, t)
        name = sensor_name(start + off)
        (frames_dir / name).write_bytes(encode_png(fr.image))
        if label_masks:
            (labels_dir / name).write_bytes(encode_png(fr.labels))
        gt_rows.extend(fr.truth)
        visible += sum(1 for g in fr.truth if g.visible)
    write_ground_truth(gt_rows, out / "ground_truth.csv")
    meta: dict[str, Any] = {
        "sensor": cfg.model_dump(mode="json"),
        "scene": scene.model_dump(mode="json"),
        "trajectories": None if trajectories is None else Path(trajectories).name,
        "seed": seed,
        "seconds": seconds,
        "frames": n,
        "start": start.isoformat(),
        "jitter_ms": jitter_ms,
        "simulator_version": SIMULATOR_VERSION,
        "label_masks": label_masks,
        "label_codes": {"background": 0, "noise": 1, "static": 2, "ghost": 3, "splash": 4, "pedestrian": "10 + id"},
        "pedestrians": len({g.id for g in gt_rows}),
        "visible_share": (visible / len(gt_rows)) if gt_rows else 0.0,
    }
    (out / "session.json").write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    return meta


def write_ground_truth(rows: list[GroundTruth], path: Path) -> None:
    """Write ``frame,t,id,x,y,vx,vy,visible`` rows (frame order, then id)."""
    with path.open("w", newline="", encoding="utf-8") as fh:
        wr = csv.writer(fh)
        wr.writerow(GT_COLUMNS)
        for g in rows:
            wr.writerow([g.frame, f"{g.t:.3f}", g.id, f"{g.x:.4f}", f"{g.y:.4f}", f"{g.vx:.4f}", f"{g.vy:.4f}", int(g.visible)])
