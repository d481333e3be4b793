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

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from pipeline.detect.types import Detection
from pipeline.track import kalman_math as km
from pipeline.track.associate import optimal_assignment
from pipeline.track.params import KalmanParams
from pipeline.track.types import Track, TrackOutput

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class KalmanTrack:
    """One filtered track.

    id: 0 while tentative, else the confirmed ID. x: (4,) state [x, y, vx, vy] (m, m/s) at time
    t (s); P: (4, 4) covariance. birth_x, birth_y: first detection (m). streak: consecutive
    hits; hits: total hits; misses: consecutive misses; age: frames since birth.
    """

    id: int
    x: F64 = field(repr=False)
    P: F64 = field(repr=False)
    t: float
    birth_x: float
    birth_y: float
    streak: int
    hits: int
    misses: int
    age: int


@dataclass(frozen=True)
class KalmanState:
    """Whole tracker state: the live tracks, the next ID to hand out and the frame count."""

    tracks: tuple[KalmanTrack, ...] = ()
    next_id: int = 1
    frames: int = 0
    t: float | None = None


def init_kalman_state() -> KalmanState:
    return KalmanState()


def _clip_speed(x: F64, vmax: float) -> F64:
    v = np.hypot(x[..., 2], x[..., 3])
    scale = np.where(v > vmax, vmax / np.maximum(v, 1e-12), 1.0)
    out = x.copy()
    out[..., 2] *= scale
    out[..., 3] *= scale
    return out


def _frozen(a: F64) -> F64:
    a = np.ascontiguousarray(a, dtype=np.float64)
    a.setflags(write=False)
    return a


def _gate_costs(
    X: F64, P: F64, det_xy: F64, R: F64, p: KalmanParams
) -> tuple[F64, NDArray[np.bool_]]:
    """Association cost (T, D) and gate mask (T, D) for predicted states X (T, 4), P (T, 4, 4)."""
    y = det_xy[None, :, :] - X[:, None, :2]  # (T, D, 2)
    dist = np.sqrt(np.einsum("tdk,tdk->td", y, y))
    if p.gate == "metric":
        return dist, dist <= p.gate_m
    S = P[:, :2, :2] + R  # (T, 2, 2)
    Sinv = np.linalg.inv(S)
    d2 = np.einsum("tdi,tij,tdj->td", y, Sinv, y)
    logdet = np.log(np.linalg.det(S))[:, None]
    valid = (d2 <= p.gate_chi2) & (dist <= p.max_gate_m)
    return d2 + logdet, valid


def kalman_step(
    state: KalmanState, detections: Sequence[Detection], t: float, p: KalmanParams
) -> tuple[KalmanState, TrackOutput]:
    """Advance the tracker by one frame at time ``t`` (s) with this frame's detections."""
    if state.t is not None and t <= state.t:
        raise ValueError(f"frame time {t} s is not after the previous frame's {state.t} s")
    R = np.eye(2) * p.meas_sigma_m**2
    det_xy = np.array([(d.x, d.y) for d in detections], dtype=np.float64).reshape(-1, 2)
    tracks = state.tracks
    n = len(tracks)

    # 1. predict every track to this frame's real timestamp
    if n:
        dt = np.array([t - tr.t for tr in tracks])
        X0 = np.stack([tr.x for tr in tracks])
        P0 = np.stack([tr.P for tr in tracks])
        X, P = km.predict(X0, P0, km.cv_transition(dt), km.cv_process_noise(dt, p.accel_sigma))
        X = _clip_speed(X, p.max_speed)
    else:
        X, P = np.zeros((0, 4)), np.zeros((0, 4, 4))

    # 2. gate and assign: confirmed tracks first, then tentative ones on what is left
    match: dict[int, int] = {}
    if n and det_xy.shape[0]:
        cost, valid = _gate_costs(X, P, det_xy, R, p)
        confirmed = np.array([tr.id > 0 for tr in tracks])
        for group in (np.flatnonzero(confirmed), np.flatnonzero(~confirmed)):
            if group.size == 0:
                continue
            free = np.array([j not in match.values() for j in range(det_xy.shape[0])])
            sub_valid = valid[group] & free[None, :]
            for gi, j in optimal_assignment(cost[group], sub_valid):
                match[int(group[gi])] = j

    # 3. update matched tracks
    if match:
        rows = np.array(sorted(match))
        z = det_xy[[match[int(i)] for i in rows]]
        Xu, Pu = km.update(X[rows], P[rows], z, R)
        X = X.copy()
        P = P.copy()
        X[rows] = _clip_speed(Xu, p.max_speed)
        P[rows] = Pu

    # 4. bookkeeping: confirmation, coasting, retirement
    next_id = state.next_id
    new_tracks: list[KalmanTrack] = []
    det_of: list[int] = []
    for i, tr in enumerate(tracks):
        j = match.get(i, -1)
        age = tr.age + 1
        if j < 0:
            misses = tr.misses + 1
            limit = p.max_misses if tr.id > 0 else p.tentative_max_misses
            if misses > limit:
                continue
            if tr.id == 0 and age >= p.tentative_max_age:
                continue
            new_tracks.append(
                KalmanTrack(tr.id, _frozen(X[i]), _frozen(P[i]), t, tr.birth_x, tr.birth_y,
                            0, tr.hits, misses, age)
            )
            det_of.append(-1)
            continue
        streak, hits, tid = tr.streak + 1, tr.hits + 1, tr.id
        if tid == 0:
            moved = math.hypot(X[i, 0] - tr.birth_x, X[i, 1] - tr.birth_y)
            if streak >= p.confirm_hits and moved >= p.min_displacement_m:
                tid, next_id = next_id, next_id + 1
            elif age >= p.tentative_max_age:
                continue
        new_tracks.append(
            KalmanTrack(tid, _frozen(X[i]), _frozen(P[i]), t, tr.birth_x, tr.birth_y,
                        streak, hits, 0, age)
        )
        det_of.append(j)

    # 5. unmatched detections start tentative tracks
    used = set(match.values())
    P_birth = np.diag(
        [p.meas_sigma_m**2, p.meas_sigma_m**2, p.init_speed_sigma**2, p.init_speed_sigma**2]
    )
    for j, d in enumerate(detections):
        if j in used:
            continue
        tid = 0
        if p.confirm_hits <= 1 and p.min_displacement_m <= 0.0:
            tid, next_id = next_id, next_id + 1
        new_tracks.append(
            KalmanTrack(tid, _frozen(np.array([d.x, d.y, 0.0, 0.0])), _frozen(P_birth.copy()), t,
                        d.x, d.y, 1, 1, 0, 0)
        )
        det_of.append(j)

    # 6. optional clean-up: a coasting track sitting on a hit track is a duplicate
    if p.merge_radius_m > 0.0:
        hit_xy = [tr.x[:2] for tr, j in zip(new_tracks, det_of, strict=True) if tr.id > 0 and j >= 0]
        keep = []
        for tr, j in zip(new_tracks, det_of, strict=True):
            dup = (
                tr.id > 0
                and j < 0
                and any(float(np.hypot(*(tr.x[:2] - h))) < p.merge_radius_m for h in hit_xy)
            )
            keep.append(not dup)
        new_tracks = [tr for tr, k in zip(new_tracks, keep, strict=True) if k]
        det_of = [j for j, k in zip(det_of, keep, strict=True) if k]

    out_tracks = tuple(
        Track(
            id=tr.id,
            t=t,
            x=float(tr.x[0]),
            y=float(tr.x[1]),
            vx=float(tr.x[2]),
            vy=float(tr.x[3]),
            status="confirmed" if tr.misses == 0 else "coasting",
            hits=tr.hits,
            misses=tr.misses,
            detection_index=j,
        )
        for tr, j in zip(new_tracks, det_of, strict=True)
        if tr.id > 0
    )
    tentative = np.array(
        [tr.x[:2] for tr in new_tracks if tr.id == 0], dtype=np.float64
    ).reshape(-1, 2)
    protected = np.array([(tr.x, tr.y) for tr in out_tracks], dtype=np.float64).reshape(-1, 2)
    new_state = KalmanState(tuple(new_tracks), next_id, state.frames + 1, t)
    out = TrackOutput(
        tracks=tuple(sorted(out_tracks, key=lambda tr: tr.id)),
        tentative_xy=tentative,
        protected_xy=protected,
        protect_radius_m=p.protect_radius_m,
    )
    return new_state, out
