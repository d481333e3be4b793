"""``kalman``: a constant-velocity Kalman filter over the history, then extrapolation.

Per axis the state is (position, velocity) with white-acceleration process noise
Q = s_a^2 [[dt^4/4, dt^3/2], [dt^3/2, dt^2]] over the real time step dt, and a position
measurement with noise s_z^2. Both axes share the same covariance (same noise, same times), so
the filter is a handful of float operations per row. The filtered state at the last row equals
the Rauch-Tung-Striebel smoothed state there, so extrapolating it is the smoother's forecast:
x(t + h) = p + v h. The filter bridges time gaps with their real dt (no fake continuous
samples are inserted) and restarts after a gap longer than ``reset_gap_s``.

This is self-contained on purpose (the tracker's Kalman maths lives in ``pipeline.track`` and is
owned there); the model is the same constant-velocity one.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from pipeline.predict.cache import Key, StateCache, state_key, tail_keys
from pipeline.predict.dataset import TrackTable, segment_starts
from pipeline.predict.types import History


class KState(NamedTuple):
    """One filter's state: position px, py (m), velocity vx, vy (m/s), the per-axis covariance
    [[p00, p01], [p01, p11]] (m^2, m^2/s, m^2/s^2; shared by both axes) and its time t (s).
    A (B, 8) array of states (`kf_step_arrays`) has these fields as columns, in this order."""

    px: float
    vx: float
    py: float
    vy: float
    p00: float
    p01: float
    p11: float
    t: float


# column of each field in the (B, 8) array form
C_PX, C_VX, C_PY, C_VY, C_P00, C_P01, C_P11, C_T = range(8)


def kf_init(t: float, x: float, y: float, meas_std: float, vel_std0: float) -> KState:
    """Filter state after the first measurement: velocity 0 with std ``vel_std0``."""
    return KState(x, 0.0, y, 0.0, meas_std**2, 0.0, vel_std0**2, t)


def kf_step(
    s: KState, t: float, x: float, y: float, accel_std: float, meas_std: float
) -> KState:
    """Predict to time t with the real dt, then update with the measurement (x, y)."""
    px, vx, py, vy, p00, p01, p11, t0 = s
    dt = t - t0
    q = accel_std * accel_std
    dt2 = dt * dt
    px += vx * dt
    py += vy * dt
    p00 = p00 + 2.0 * dt * p01 + dt2 * p11 + q * dt2 * dt2 * 0.25
    p01 = p01 + dt * p11 + q * dt2 * dt * 0.5
    p11 = p11 + q * dt2
    sinv = 1.0 / (p00 + meas_std * meas_std)
    k0 = p00 * sinv
    k1 = p01 * sinv
    ex = x - px
    ey = y - py
    px += k0 * ex
    vx += k1 * ex
    py += k0 * ey
    vy += k1 * ey
    p11 = p11 - k1 * p01
    p01 = (1.0 - k0) * p01
    p00 = (1.0 - k0) * p00
    return KState(px, vx, py, vy, p00, p01, p11, t)


def kf_step_arrays(
    s: NDArray[np.float64],
    t: NDArray[np.float64],
    x: NDArray[np.float64],
    y: NDArray[np.float64],
    accel_std: float,
    meas_std: float,
) -> NDArray[np.float64]:
    """:func:`kf_step` for B filters at once: states s (B, 8), measurements t, x, y (B,) -> (B, 8).

    The float operations are the same as :func:`kf_step`'s, in the same order, so results are
    identical.
    """
    px, vx, py, vy, p00, p01, p11, t0 = (s[:, k] for k in range(8))  # the KState columns
    dt = t - t0
    q = accel_std * accel_std
    dt2 = dt * dt
    px = px + vx * dt
    py = py + vy * dt
    p00 = p00 + 2.0 * dt * p01 + dt2 * p11 + q * dt2 * dt2 * 0.25
    p01 = p01 + dt * p11 + q * dt2 * dt * 0.5
    p11 = p11 + q * dt2
    sinv = 1.0 / (p00 + meas_std * meas_std)
    k0 = p00 * sinv
    k1 = p01 * sinv
    ex = x - px
    ey = y - py
    out = np.empty_like(s)
    out[:, C_PX] = px + k0 * ex
    out[:, C_VX] = vx + k1 * ex
    out[:, C_PY] = py + k0 * ey
    out[:, C_VY] = vy + k1 * ey
    out[:, C_P11] = p11 - k1 * p01
    out[:, C_P01] = (1.0 - k0) * p01
    out[:, C_P00] = (1.0 - k0) * p00
    out[:, C_T] = t
    return out


class KalmanPredictor:
    """Constant-velocity Kalman filter forecast (see module docstring).

    accel_std: white-acceleration std (m/s^2); meas_std: centroid noise std (m); vel_std0:
    initial velocity std (m/s); reset_gap_s: restart the filter after a longer gap (s).
    """

    name = "kalman"

    def __init__(
        self,
        horizon_s: float = 1.0,
        accel_std: float = 1.0,
        meas_std: float = 0.1,
        reset_gap_s: float = 2.0,
        vel_std0: float = 1.5,
    ) -> None:
        self.horizon_s = float(horizon_s)
        self.accel_std = float(accel_std)
        self.meas_std = float(meas_std)
        self.reset_gap_s = float(reset_gap_s)
        self.vel_std0 = float(vel_std0)
        self._cache: StateCache[KState] = StateCache()

    def _advance(self, s: KState | None, t: float, x: float, y: float) -> KState:
        if s is None or t - s.t > self.reset_gap_s or t <= s.t:
            return kf_init(t, x, y, self.meas_std, self.vel_std0)
        return kf_step(s, t, x, y, self.accel_std, self.meas_std)

    def predict(self, histories: Sequence[History]) -> NDArray[np.float64]:
        """(N, 2) positions (m) at t_last + horizon; filter states are cached between calls.

        Histories that extend a cached row by one row (the online case) are advanced together
        with array maths (:func:`kf_step_arrays`, same float operations as :func:`kf_step`);
        the others fall back to the per-row filter from the latest cached row (or the start).
        """
        n_h = len(histories)
        out = np.empty((n_h, 2))
        h = self.horizon_s
        cache = self._cache
        warm_i: list[int] = []
        warm_s: list[KState] = []
        warm_m: list[tuple[float, float, float]] = []
        warm_k: list[Key] = []
        for i, hist in enumerate(histories):
            n = hist.t.shape[0]
            key, prev_key = tail_keys(hist)
            s: KState | None = cache.get(key)
            if s is not None:
                out[i, 0] = s.px + s.vx * h
                out[i, 1] = s.py + s.vy * h
                continue
            if prev_key is not None:
                prev = cache.get(prev_key)
                if prev is not None:
                    warm_i.append(i)
                    warm_s.append(prev)
                    warm_m.append((float(hist.t[-1]), float(hist.x[-1]), float(hist.y[-1])))
                    warm_k.append(key)
                    continue
            start = 0
            for back in range(n - 3, max(-1, n - 5), -1):
                hit = cache.get(state_key(hist, back + 1))
                if hit is not None:
                    s, start = hit, back + 1
                    break
            for j in range(start, n):
                s = self._advance(s, float(hist.t[j]), float(hist.x[j]), float(hist.y[j]))
            assert s is not None
            cache.put(key, s)
            out[i, 0] = s.px + s.vx * h
            out[i, 1] = s.py + s.vy * h
        if warm_i:
            st = np.array(warm_s)
            m = np.array(warm_m)
            new = kf_step_arrays(st, m[:, 0], m[:, 1], m[:, 2], self.accel_std, self.meas_std)
            mt, mx, my = m[:, 0], m[:, 1], m[:, 2]  # this row's time and measurement
            reset = (mt - st[:, C_T] > self.reset_gap_s) | (mt <= st[:, C_T])
            if reset.any():  # the same restart as kf_init
                new[reset, C_PX] = mx[reset]
                new[reset, C_VX] = 0.0
                new[reset, C_PY] = my[reset]
                new[reset, C_VY] = 0.0
                new[reset, C_P00] = self.meas_std**2
                new[reset, C_P01] = 0.0
                new[reset, C_P11] = self.vel_std0**2
                new[reset, C_T] = mt[reset]
            wi = np.asarray(warm_i)
            out[wi, 0] = new[:, C_PX] + new[:, C_VX] * h
            out[wi, 1] = new[:, C_PY] + new[:, C_VY] * h
            make = tuple.__new__  # KState from a row without the named constructor's overhead
            for key, row in zip(warm_k, new.tolist(), strict=True):
                cache.put(key, make(KState, row))
        cache.tick()
        return out

    def predict_table(self, table: TrackTable) -> NDArray[np.float64]:
        """(N, 2) causal forecast for every row (filter run per id in time order)."""
        n = len(table)
        out = np.empty((n, 2))
        new_id = segment_starts(table.code, table.t, np.inf)
        h = self.horizon_s
        s: KState | None = None
        t, x, y = table.t.tolist(), table.x.tolist(), table.y.tolist()
        for k in range(n):
            if new_id[k]:
                s = None
            s = self._advance(s, t[k], x[k], y[k])
            out[k, 0] = s.px + s.vx * h
            out[k, 1] = s.py + s.vy * h
        return out
