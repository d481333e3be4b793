"""Predictive tracker proposed in the Discussion (V.B-C) and Conclusion, as a pure step.

Each track carries a constant-velocity Kalman filter ``[x, y, vx, vy]``. Every frame all tracks
are predicted to that frame's real timestamp (process noise scaled by the elapsed time), each
detection is gated around the predicted point (Mahalanobis chi-square or a metric radius, with a
hard metric cap) and matched by a globally optimal assignment
(``scipy.optimize.linear_sum_assignment``): confirmed tracks first, then tentative ones with the
detections left over. A tentative track becomes an ID after ``confirm_hits`` consecutive hits
*and* once it has moved ``min_displacement_m`` from where it was born (static clutter never
does). Confirmed tracks coast on the prediction through up to ``max_misses`` misses while their
covariance (and so the gate) grows, and are retired on the next one. Reported positions and
velocities are the filter's posterior (smoothed) estimates.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pipeline.detect.types import Detection
from pipeline.frames import check_frame_time
from pipeline.track import kalman_math as km
from pipeline.track.associate import optimal_assignment
from pipeline.track.params import KalmanParams
from pipeline.track.types import Track, TrackOutput

F64 = NDArray[np.float64]


_I64 = NDArray[np.int64]


def _ro(a: NDArray[Any]) -> NDArray[Any]:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class KalmanState:
    """Whole tracker state, one row per live track (tentative or confirmed), arrays read-only.

    ids: (N,) 0 while tentative, else the confirmed ID. X: (N, 4) state [x, y, vx, vy]
    (m, m/s) at time ``t`` (s; every track is kept at the last frame's time). P: (N, 4, 4)
    covariances. birth: (N, 2) first detection (m); birth_t: (N,) its time (s). streak: (N,)
    consecutive hits; hits: (N,) total hits; misses: (N,) consecutive misses; age: (N,) frames
    since birth. pts: (N,) running mean (weight 0.3 per hit) of the n_points of the detections
    taken. live: (N,) running mean (weight 0.3 per hit) of their liveness (NaN until one was
    measured). lost_ids: (L,) retired confirmed IDs still remembered for revival (``revive_s``),
    lost_xy: (L, 2) their last positions (m), lost_t: (L,) their retirement times (s).
    seen_t: (N,) time (s) of each track's latest hit.
    next_id: the next ID to hand out; frames: frames seen. fov: the sensor's field of view
    (x_min, x_max, y_min, y_max) m, or None when unknown (then no track is retired for having
    left it, ``exit_margin_m``).
    """

    ids: _I64 = field(default_factory=lambda: _ro(np.zeros(0, np.int64)), repr=False)
    X: F64 = field(default_factory=lambda: _ro(np.zeros((0, 4))), repr=False)
    P: F64 = field(default_factory=lambda: _ro(np.zeros((0, 4, 4))), repr=False)
    birth: F64 = field(default_factory=lambda: _ro(np.zeros((0, 2))), repr=False)
    streak: _I64 = field(default_factory=lambda: _ro(np.zeros(0, np.int64)), repr=False)
    hits: _I64 = field(default_factory=lambda: _ro(np.zeros(0, np.int64)), repr=False)
    misses: _I64 = field(default_factory=lambda: _ro(np.zeros(0, np.int64)), repr=False)
    age: _I64 = field(default_factory=lambda: _ro(np.zeros(0, np.int64)), repr=False)
    birth_t: F64 = field(default_factory=lambda: _ro(np.zeros(0)), repr=False)
    pts: F64 = field(default_factory=lambda: _ro(np.zeros(0)), repr=False)
    live: F64 = field(default_factory=lambda: _ro(np.zeros(0)), repr=False)
    lost_ids: _I64 = field(default_factory=lambda: _ro(np.zeros(0, np.int64)), repr=False)
    lost_xy: F64 = field(default_factory=lambda: _ro(np.zeros((0, 2))), repr=False)
    lost_t: F64 = field(default_factory=lambda: _ro(np.zeros(0)), repr=False)
    seen_t: F64 = field(default_factory=lambda: _ro(np.zeros(0)), repr=False)
    next_id: int = 1
    frames: int = 0
    t: float | None = None
    fov: tuple[float, float, float, float] | None = None

    @property
    def n(self) -> int:
        return int(self.ids.shape[0])


def init_kalman_state(fov: tuple[float, float, float, float] | None = None) -> KalmanState:
    """An empty state; ``fov`` (x_min, x_max, y_min, y_max) m: the field of view tracks leave."""
    return KalmanState(fov=None if fov is None else tuple(float(v) for v in fov))  # type: ignore[arg-type]


def _clip_speed(X: F64, vmax: float) -> F64:
    v = np.hypot(X[:, 2], X[:, 3])
    over = v > vmax
    if not over.any():
        return X
    X = X.copy()
    X[over, 2:] *= (vmax / v[over])[:, None]
    return X


def _gate_costs(
    X: F64, P: F64, det_xy: F64, r2: float, p: KalmanParams, coasting: NDArray[np.bool_]
) -> tuple[F64, NDArray[np.bool_]]:
    """Association cost (T, D) and gate mask (T, D) for predicted states X (T, 4), P (T, 4, 4).

    Mahalanobis: cost = d^2 + ln det S (the negative log-likelihood up to a constant, so an
    uncertain coasting track does not win by its wide gate alone); metric: cost = distance.
    The tracks flagged in ``coasting`` (T,) (missed the last frame) get their metric limit
    (``max_gate_m``, or ``gate_m`` for the metric gate) widened by ``reacquire_gate_m -
    max_gate_m`` when that is positive, so a track can be re-acquired after a gap.
    """
    y0 = det_xy[None, :, 0] - X[:, None, 0]
    y1 = det_xy[None, :, 1] - X[:, None, 1]
    dist = np.sqrt(y0 * y0 + y1 * y1)
    extra = np.where(coasting, max(0.0, p.reacquire_gate_m - p.max_gate_m), 0.0)[:, None]
    if p.gate == "metric":
        return dist, dist <= p.gate_m + extra
    cap = p.max_gate_m + extra
    a = (P[:, 0, 0] + r2)[:, None]
    b = P[:, 0, 1][:, None]
    d = (P[:, 1, 1] + r2)[:, None]
    det = a * d - b * b
    d2 = (d * y0 * y0 - 2.0 * b * y0 * y1 + a * y1 * y1) / det
    valid = (d2 <= p.gate_chi2) & (dist <= cap)
    return d2 + np.log(det), valid


def _duplicates(
    X: F64, ids: _I64, hits: _I64, keep: NDArray[np.bool_], radius: float
) -> NDArray[np.bool_]:
    """Confirmed tracks (N,) that duplicate another one: of every pair of kept confirmed tracks
    whose positions are within ``radius`` (m), the one with fewer hits (then the younger ID)."""
    dup = np.zeros(ids.shape[0], dtype=bool)
    live = np.flatnonzero((ids > 0) & keep)
    if live.size < 2:
        return dup
    order = live[np.lexsort((ids[live], -hits[live]))]  # strongest first
    for a, i in enumerate(order.tolist()):
        if dup[i]:
            continue
        rest = order[a + 1 :]
        rest = rest[~dup[rest]]
        near = np.hypot(X[rest, 0] - X[i, 0], X[rest, 1] - X[i, 1]) < radius
        dup[rest[near]] = True
    return dup


def _shadowed(X: F64, ids: _I64, width_m: float, depth_m: float) -> NDArray[np.bool_]:
    """Confirmed tracks (N,) whose position (X (N, 4), m) is in the acoustic shadow of a nearer
    confirmed track: further from the sensor (the origin) along that track's line of sight by
    more than ``depth_m`` (m) and within ``width_m`` (m) of it, measured across the line of
    sight at the far track's position - a strip of constant width behind the occluder, not a
    cone (a cone, the occluder within ``width_m`` of the far track's line of sight, was measured
    no better). Tentative tracks neither cast nor receive a shadow; hidden coasting confirmed
    tracks do both."""
    out = np.zeros(ids.shape[0], dtype=bool)
    conf = np.flatnonzero(ids > 0)
    if width_m <= 0.0 or conf.size < 2:
        return out
    xy = X[conf, :2]
    r = np.hypot(xy[:, 0], xy[:, 1])
    u = xy / np.maximum(r, 1e-9)[:, None]  # unit lines of sight (C, 2)
    # far track i, occluder j: lateral offset of i from j's line of sight
    lat = np.abs(xy[:, None, 0] * u[None, :, 1] - xy[:, None, 1] * u[None, :, 0])
    along = xy[:, None, 0] * u[None, :, 0] + xy[:, None, 1] * u[None, :, 1]
    behind = along - r[None, :] > depth_m
    np.fill_diagonal(behind, False)
    sh = (behind & (lat < width_m)).any(axis=1)
    out[conf[sh]] = True
    return out


def _share_rows(
    X: F64, det_xy: F64, ids: _I64, det_of: _I64, valid: NDArray[np.bool_], gate_m: float
) -> _I64:
    """For every track (T,), the detection it may share (-1 if none): unmatched confirmed
    tracks only, among detections already assigned to a confirmed track, inside the track's
    gate (``valid`` (T, D)) and within ``gate_m`` (m) of its prediction; the nearest wins."""
    out = np.full(ids.shape[0], -1, dtype=np.int64)
    owned = np.unique(det_of[(ids > 0) & (det_of >= 0)])
    if owned.size == 0:
        return out
    for i in np.flatnonzero((ids > 0) & (det_of < 0)).tolist():
        d = np.hypot(det_xy[owned, 0] - X[i, 0], det_xy[owned, 1] - X[i, 1])
        ok = (d <= gate_m) & valid[i, owned]
        if ok.any():
            out[i] = owned[ok][int(np.argmin(d[ok]))]
    return out


def _revival(lost_xy: F64, lost_t: F64, birth_xy: F64, birth_t: float, p: KalmanParams) -> int:
    """Index of the remembered retired track (L,) a new confirmation continues, or -1.

    The gate is ``revive_gate_m + revive_speed * gap`` (gap = the time from the retirement to
    the new track's birth, 0 if it was born before the old one retired); the nearest wins.
    """
    if p.revive_s <= 0.0 or lost_xy.shape[0] == 0:
        return -1
    d = np.hypot(lost_xy[:, 0] - birth_xy[0], lost_xy[:, 1] - birth_xy[1])
    gap = np.maximum(birth_t - lost_t, 0.0)
    ok = d <= p.revive_gate_m + p.revive_speed * gap
    if not ok.any():
        return -1
    return int(np.flatnonzero(ok)[np.argmin(d[ok])])


def _handover(X: F64, ids: _I64, busy: NDArray[np.bool_], birth_xy: F64, p: KalmanParams) -> int:
    """Index of the slow confirmed track (T,) a new confirmation born at ``birth_xy`` takes the
    ID of (``handover_m``, ``handover_speed``), or -1; ``busy`` tracks are skipped."""
    if p.handover_m <= 0.0:
        return -1
    cand = (ids > 0) & ~busy & (np.hypot(X[:, 2], X[:, 3]) < p.handover_speed)
    if not cand.any():
        return -1
    idx = np.flatnonzero(cand)
    d = np.hypot(X[idx, 0] - birth_xy[0], X[idx, 1] - birth_xy[1])
    if d.min() > p.handover_m:
        return -1
    return int(idx[np.argmin(d)])


def kalman_step(
    state: KalmanState, detections: Sequence[Detection], t: float, p: KalmanParams
) -> tuple[KalmanState, TrackOutput]:
    """Advance the tracker by one frame at time ``t`` (s) with this frame's detections."""
    check_frame_time(t, "tracker", state.t)
    t = float(t)
    r2 = p.meas_sigma_m**2
    R = np.eye(2) * r2
    n_det = len(detections)
    det_xy = np.array([(d.x, d.y) for d in detections], dtype=np.float64).reshape(-1, 2)
    det_pts = np.array([d.n_points for d in detections], dtype=np.float64)
    det_live = np.array(
        [np.nan if d.liveness is None else d.liveness for d in detections], dtype=np.float64
    )
    n = state.n
    ids = state.ids

    # 1. predict every track to this frame's real timestamp
    X, P = state.X, state.P
    if n and state.t is not None:
        dt = t - state.t
        X, P = km.predict(X, P, km.cv_transition(dt), km.cv_process_noise(dt, p.accel_sigma))
        X = _clip_speed(X, p.max_speed)

    # 2. gate and assign: confirmed tracks first (a track in another's acoustic shadow pays
    # shadow_penalty), then tentative ones on what is left
    shadow = _shadowed(X, ids, p.shadow_width_m, p.shadow_depth_m)
    det_of = np.full(n, -1, dtype=np.int64)
    free = np.ones(n_det, dtype=bool)
    valid = np.zeros((n, n_det), dtype=bool)
    if n and n_det:
        cost, valid = _gate_costs(X, P, det_xy, r2, p, (ids > 0) & (state.misses > 0))
        # tracks unseen for longer than max_coast_s (a time gap) take nothing: they retire
        valid &= ((t - state.seen_t) <= p.max_coast_s)[:, None]
        if p.red_for_tentatives_only:
            red = np.array([d.band == "red" for d in detections], dtype=bool)
            if red.any():
                valid = valid & ~((ids > 0)[:, None] & red[None, :])
        if shadow.any():
            cost = cost + np.where(shadow, p.shadow_penalty, 0.0)[:, None]
        for group in (np.flatnonzero(ids > 0), np.flatnonzero(ids == 0)):
            if group.size == 0 or not free.any():
                continue
            for gi, j in optimal_assignment(cost[group], valid[group] & free[None, :]):
                det_of[group[gi]] = j
                free[j] = False

    # 2b. merged blobs: a confirmed track left over may share a confirmed track's detection
    shared = np.zeros(n, dtype=bool)
    if p.share_gate_m > 0.0 and n and n_det:
        # shadowed tracks neither share a detection nor lend the one they took
        rows_sh = _share_rows(X, det_xy, np.where(shadow, 0, ids), det_of, valid, p.share_gate_m)
        shared = rows_sh >= 0
        det_of = np.where(shared, rows_sh, det_of)

    # 3. update matched tracks (shared detections with the wider share_sigma_m)
    m = det_of >= 0
    if m.any():
        X = X.copy()
        P = P.copy()
        for sel, Rk in ((m & ~shared, R), (shared, np.eye(2) * p.share_sigma_m**2)):
            rows = np.flatnonzero(sel)
            if rows.size:
                Xu, Pu = km.update(X[rows], P[rows], det_xy[det_of[rows]], Rk)
                X[rows] = _clip_speed(Xu, p.max_speed)
                P[rows] = Pu

    # 3b. coasting tracks slow down (pedestrians who vanish often stopped), if asked to
    if p.coast_speed_halflife_s > 0.0 and state.t is not None and (~m).any():
        X = X.copy()
        X[~m, 2:] *= 0.5 ** ((t - state.t) / p.coast_speed_halflife_s)

    # 4. bookkeeping: confirmation, coasting, retirement
    streak = np.where(m, state.streak + 1, 0)
    hits = state.hits + m
    misses = np.where(m, 0, state.misses + 1)
    seen_t = np.where(m, t, state.seen_t)
    age = state.age + 1
    ids = ids.copy()
    tentative = ids == 0
    moved = np.hypot(X[:, 0] - state.birth[:, 0], X[:, 1] - state.birth[:, 1])
    live = state.live
    if n_det and m.any():
        dl = det_live[np.maximum(det_of, 0)]
        dl = np.where(m, dl, np.nan)
        live = np.where(np.isnan(dl), live, np.where(np.isnan(live), dl, 0.7 * live + 0.3 * dl))
    promote = tentative & m & (streak >= p.confirm_hits) & (moved >= p.min_displacement_m)
    if p.live_confirm_level > 0.0:
        promote |= tentative & m & (hits >= p.live_confirm_hits) & (live >= p.live_confirm_level)
    if p.live_floor > 0.0:
        promote &= ~(live < p.live_floor)
    next_id = state.next_id
    lost_ids, lost_xy, lost_t = state.lost_ids, state.lost_xy, state.lost_t
    if p.revive_s > 0.0 and lost_ids.size:
        alive = (t - lost_t) <= p.revive_s
        lost_ids, lost_xy, lost_t = lost_ids[alive], lost_xy[alive], lost_t[alive]
    handed = np.zeros(n, dtype=bool)
    for i in np.flatnonzero(promote).tolist():
        j = _revival(lost_xy, lost_t, state.birth[i], float(state.birth_t[i]), p)
        h = _handover(X, ids, promote | handed, state.birth[i], p)
        if h >= 0:
            ids[i] = ids[h]
            handed[h] = True
        elif j >= 0:
            ids[i] = lost_ids[j]
            lost_ids = np.delete(lost_ids, j)
            lost_xy = np.delete(lost_xy, j, axis=0)
            lost_t = np.delete(lost_t, j)
        else:
            ids[i] = next_id
            next_id += 1
    keep = np.where(ids > 0, misses <= p.max_misses, misses <= p.tentative_max_misses)
    keep &= (t - seen_t) <= p.max_coast_s  # a time gap in the recording counts by its length
    keep &= ~((ids == 0) & (age >= p.tentative_max_age))
    keep &= ~handed
    exited = np.zeros(n, dtype=bool)
    if state.fov is not None and p.exit_margin_m >= 0.0:
        # a missed track predicted outside the field of view has walked out of it: retired at
        # once (not coasted, reported or protected outside the image, never revived)
        fx0, fx1, fy0, fy1 = state.fov
        mg = p.exit_margin_m
        outside = (X[:, 0] < fx0 - mg) | (X[:, 0] > fx1 + mg) | (X[:, 1] < fy0 - mg) | (X[:, 1] > fy1 + mg)
        exited = ~m & outside
        keep &= ~exited
    pts = np.where(m, 0.7 * state.pts + 0.3 * det_pts[np.maximum(det_of, 0)] if n_det else 0.0, state.pts)
    if p.static_min_points > 0 or p.live_floor > 0.0:
        # slow confirmed tracks on small (static_min_points) or dead (live_floor) echoes
        slow = (ids > 0) & (np.hypot(X[:, 2], X[:, 3]) < p.static_speed)
        if p.static_min_points > 0:
            keep &= ~(slow & (pts < p.static_min_points))
        if p.live_floor > 0.0:
            keep &= ~(slow & (live < p.live_floor))
    if p.revive_s > 0.0:
        gone = (ids > 0) & ~keep & ~handed & ~exited
        lost_ids = np.concatenate([lost_ids, ids[gone]])
        lost_xy = np.concatenate([lost_xy, X[gone, :2]])
        lost_t = np.concatenate([lost_t, np.full(int(gone.sum()), t)])
    if p.merge_distance_m > 0.0:
        keep &= ~_duplicates(X, ids, hits, keep, p.merge_distance_m)

    # 5. unmatched detections start tentative tracks
    if p.birth_exclusion_m > 0.0 and free.any() and (ids > 0).any():
        cx = X[ids > 0, :2]
        dd = np.hypot(det_xy[:, None, 0] - cx[None, :, 0], det_xy[:, None, 1] - cx[None, :, 1])
        free &= dd.min(axis=1) > p.birth_exclusion_m
    born = np.flatnonzero(free)
    nb = born.size
    b_ids = np.zeros(nb, dtype=np.int64)
    if nb and p.confirm_hits <= 1 and p.min_displacement_m <= 0.0:
        b_ids = np.arange(next_id, next_id + nb, dtype=np.int64)
        next_id += nb
    bX = np.zeros((nb, 4))
    bX[:, :2] = det_xy[born]
    P_birth = np.diag([r2, r2, p.init_speed_sigma**2, p.init_speed_sigma**2])
    one = np.ones(nb, dtype=np.int64)

    new = KalmanState(
        ids=_ro(np.concatenate([ids[keep], b_ids])),
        X=_ro(np.concatenate([X[keep], bX])),
        P=_ro(np.concatenate([P[keep], np.broadcast_to(P_birth, (nb, 4, 4))])),
        birth=_ro(np.concatenate([state.birth[keep], det_xy[born]])),
        streak=_ro(np.concatenate([streak[keep], one])),
        hits=_ro(np.concatenate([hits[keep], one])),
        misses=_ro(np.concatenate([misses[keep], 0 * one])),
        age=_ro(np.concatenate([age[keep], 0 * one])),
        birth_t=_ro(np.concatenate([state.birth_t[keep], np.full(nb, t)])),
        pts=_ro(np.concatenate([pts[keep], det_pts[born]])),
        live=_ro(np.concatenate([live[keep], det_live[born]])),
        lost_ids=_ro(lost_ids),
        lost_xy=_ro(lost_xy.reshape(-1, 2)),
        lost_t=_ro(lost_t),
        seen_t=_ro(np.concatenate([seen_t[keep], np.full(nb, t)])),
        next_id=next_id,
        frames=state.frames + 1,
        t=t,
        fov=state.fov,
    )
    det_rows = np.concatenate([det_of[keep], born])

    conf = np.flatnonzero(new.ids > 0)
    conf = conf[np.argsort(new.ids[conf], kind="stable")]
    shown = conf[new.misses[conf] <= p.report_max_misses]
    Xc = new.X[shown].tolist()
    if p.report_position == "detection":
        for k, i in enumerate(shown.tolist()):
            if new.misses[i] == 0 and det_rows[i] >= 0:
                Xc[k][0], Xc[k][1] = det_xy[det_rows[i]].tolist()
    out_tracks = tuple(
        Track(
            id=int(new.ids[i]),
            t=t,
            x=xc[0],
            y=xc[1],
            vx=xc[2],
            vy=xc[3],
            status="confirmed" if new.misses[i] == 0 else "coasting",
            hits=int(new.hits[i]),
            misses=int(new.misses[i]),
            detection_index=int(det_rows[i]),
        )
        for i, xc in zip(shown.tolist(), Xc, strict=True)
    )
    out = TrackOutput(
        tracks=out_tracks,
        tentative_xy=new.X[new.ids == 0, :2].copy(),
        protected_xy=new.X[shown, :2].copy(),
        protect_radius_m=p.protect_radius_m,
    )
    return new, out
