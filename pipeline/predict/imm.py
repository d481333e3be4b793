"""``imm``: an interacting-multiple-model filter with a walking and a standing mode.

Pedestrians either walk (roughly constant velocity, changing slowly) or stand (position fixed,
the centroid jittering). One constant-velocity Kalman filter cannot do both: tuned for walkers
it turns a standing person's centroid noise into a velocity and throws the forecast away from
them; tuned for standing it lags every walker. The IMM filter (Blom and Bar-Shalom 1988) runs
both models per track and weighs them by how well each explains the measurements:

- **walk**: per axis the state (p, v) with white-acceleration noise ``accel_std`` (m/s^2),
  Q = s_a^2 [[dt^4/4, dt^3/2], [dt^3/2, dt^2]] over the real time step dt;
- **stand**: per axis the position p only, a random walk of ``stand_std`` (m per sqrt(s))
  for the slow sway of a standing person; seen from the walk mode its velocity is 0 with
  std ``start_vel_std`` (m/s), the speed a standing person may start walking at;
- **switching**: walk -> stand at rate ``rate_stop`` and stand -> walk at rate
  ``rate_start`` (1/s), i.e. probabilities 1 - exp(-rate dt) per step;
- **measurement**: the centroid with noise ``meas_std`` (m) per axis.

Each row: mixing (each mode starts from the probability-weighted blend of both modes' states,
including the spread of their means), per-mode predict over dt and update, mode probabilities
from the innovation likelihoods. The forecast at t + h is the mixture mean: mu_walk (p + v h)
+ mu_stand p, per axis. Its spread ``sigma_m`` is the mixture's per-axis 1-sigma of that
forecast (mode variances, including the unknown acceleration over h, plus the spread of the
two modes' forecasts; the axes' variances averaged), times ``spread_scale``; the true position
lies within 2.45 sigma (the 95 % radius of a 2-D Gaussian) in about 95 % of cases when the
scale is calibrated (docs/prediction.md). A time step > ``reset_gap_s`` restarts the filter.

Everything is array maths over B tracks at once (:func:`imm_step`), so a frame of 50 tracks
is one vectorised step, and a whole table is evaluated with one step per row index. The
predictor classes (`IMMPredictor`, and the bank of several settings `BankPredictor`) are in
:mod:`pipeline.predict.bank`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

# columns of the (B, NCOL) state array: per axis a in (x, y) walk p, v, P00, P01, P11;
# stand p, P; then the walk probability and the time of the last row
WX, WVX, WX00, WX01, WX11, WY, WVY, WY00, WY01, WY11, SX, SXV, SY, SYV, MU, T = range(16)
NCOL = 16
LOG_2PI = float(np.log(2.0 * np.pi))
SIGMA_95 = 2.4477  # radius of the 95 % circle of an isotropic 2-D Gaussian, in sigmas


@dataclass(frozen=True)
class IMMSettings:
    """The filter's noise and switching settings (see the module docstring; units there)."""

    accel_std: float = 1.0
    meas_std: float = 0.08
    stand_std: float = 0.02
    start_vel_std: float = 0.5
    rate_stop: float = 0.1
    rate_start: float = 0.2
    mu_walk0: float = 0.5
    vel_std0: float = 1.5
    reset_gap_s: float = 2.0
    spread_scale: float = 1.0


@dataclass(frozen=True)
class SettingsArrays:
    """`IMMSettings` with one value per state row ((B,) arrays), for stepping rows of
    different settings (the members of a bank) in one array step."""

    accel_std: FloatArray
    meas_std: FloatArray
    stand_std: FloatArray
    start_vel_std: FloatArray
    rate_stop: FloatArray
    rate_start: FloatArray
    mu_walk0: FloatArray
    vel_std0: FloatArray
    reset_gap_s: FloatArray
    spread_scale: FloatArray

    @classmethod
    def tile(cls, members: tuple[IMMSettings, ...], b: int) -> SettingsArrays:
        """Rows b * K + k have member k's settings (K = len(members), b tracks)."""
        f = cls.__dataclass_fields__
        return cls(**{k: np.tile(np.array([getattr(m, k) for m in members], dtype=np.float64), b) for k in f})


Settings = IMMSettings | SettingsArrays


def imm_init(t: FloatArray, x: FloatArray, y: FloatArray, s: Settings) -> FloatArray:
    """(B, NCOL) states after a first measurement at t, x, y (B,)."""
    b = t.shape[0]
    r = s.meas_std**2
    out = np.zeros((b, NCOL))
    out[:, WX] = x
    out[:, WY] = y
    out[:, SX] = x
    out[:, SY] = y
    out[:, WX00] = out[:, WY00] = r
    out[:, WX11] = out[:, WY11] = s.vel_std0**2
    out[:, SXV] = out[:, SYV] = r
    out[:, MU] = s.mu_walk0
    out[:, T] = t
    return out


def _axis(
    st: FloatArray, dt: FloatArray, z: FloatArray, cols: tuple[int, int, int, int, int, int, int],
    w_ww: FloatArray, w_sw: FloatArray, w_ws: FloatArray, w_ss: FloatArray, s: Settings,
    out: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """Mix, predict and update one axis; writes ``out``; returns the two modes' innovation
    log-likelihood terms (B,) for this axis."""
    cp, cv, c00, c01, c11, csp, csv = cols
    p, v, a, b, c = st[:, cp], st[:, cv], st[:, c00], st[:, c01], st[:, c11]
    sp, sv = st[:, csp], st[:, csv]
    v0 = s.start_vel_std**2
    # mixing into walk: blend of walk (p, v, P) and stand (sp, 0, diag(sv, v0))
    mp = w_ww * p + w_sw * sp
    mv = w_ww * v
    dpw, dvw = p - mp, v - mv
    dps, dvs = sp - mp, -mv
    a = w_ww * (a + dpw * dpw) + w_sw * (sv + dps * dps)
    b = w_ww * (b + dpw * dvw) + w_sw * (dps * dvs)
    c = w_ww * (c + dvw * dvw) + w_sw * (v0 + dvs * dvs)
    # mixing into stand (position only)
    ms = w_ws * p + w_ss * sp
    svm = w_ws * (st[:, c00] + (p - ms) ** 2) + w_ss * (sv + (sp - ms) ** 2)
    # predict
    q = s.accel_std**2
    dt2 = dt * dt
    p = mp + mv * dt
    a = a + 2.0 * dt * b + dt2 * c + q * dt2 * dt2 * 0.25
    b = b + dt * c + q * dt2 * dt * 0.5
    c = c + q * dt2
    svm = svm + s.stand_std**2 * dt
    # update
    r = s.meas_std**2
    ew = z - p
    sw = a + r
    k0 = a / sw
    k1 = b / sw
    out[:, cp] = p + k0 * ew
    out[:, cv] = mv + k1 * ew
    out[:, c11] = c - k1 * b
    out[:, c01] = (1.0 - k0) * b
    out[:, c00] = (1.0 - k0) * a
    es = z - ms
    ss = svm + r
    out[:, csp] = ms + svm / ss * es
    out[:, csv] = svm * r / ss
    return -0.5 * (ew * ew / sw + np.log(sw)), -0.5 * (es * es / ss + np.log(ss))


def imm_step(st: FloatArray, t: FloatArray, x: FloatArray, y: FloatArray, s: Settings) -> FloatArray:
    """One row for B tracks: states (B, NCOL), measurement times t and positions x, y (B,)
    -> new states (B, NCOL). Rows after a gap > reset_gap_s (or not after the state's time)
    restart the filter."""
    return imm_step_ll(st, t, x, y, s)[0]


def imm_step_ll(
    st: FloatArray, t: FloatArray, x: FloatArray, y: FloatArray, s: Settings
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """:func:`imm_step` plus the measurement's predictive log-likelihood (B,) (up to a
    constant shared by all settings) and the (B,) restart flags."""
    dt = t - st[:, T]
    reset = (dt > s.reset_gap_s) | (dt <= 0.0)
    dt = np.where(reset, 0.25, dt)
    mu_w = st[:, MU]
    mu_s = 1.0 - mu_w
    p_stop = 1.0 - np.exp(-s.rate_stop * dt)
    p_start = 1.0 - np.exp(-s.rate_start * dt)
    c_w = (1.0 - p_stop) * mu_w + p_start * mu_s
    c_s = p_stop * mu_w + (1.0 - p_start) * mu_s
    w_ww = (1.0 - p_stop) * mu_w / c_w
    w_sw = 1.0 - w_ww
    w_ws = p_stop * mu_w / c_s
    w_ss = 1.0 - w_ws
    out = np.empty_like(st)
    lw_x, ls_x = _axis(st, dt, x, (WX, WVX, WX00, WX01, WX11, SX, SXV), w_ww, w_sw, w_ws, w_ss, s, out)
    lw_y, ls_y = _axis(st, dt, y, (WY, WVY, WY00, WY01, WY11, SY, SYV), w_ww, w_sw, w_ws, w_ss, s, out)
    lw = lw_x + lw_y + np.log(c_w)
    ls = ls_x + ls_y + np.log(c_s)
    m = np.maximum(lw, ls)
    ew, es = np.exp(lw - m), np.exp(ls - m)
    out[:, MU] = np.clip(ew / (ew + es), 1e-6, 1.0 - 1e-6)
    out[:, T] = t
    ll = m + np.log(ew + es)
    if reset.any():
        out[reset] = imm_init(t, x, y, s)[reset]
        ll[reset] = 0.0
    return out, ll, reset


def imm_forecast(
    st: FloatArray, h: float, s: Settings, forecast_accel_std: float | None = None
) -> tuple[FloatArray, FloatArray]:
    """(B, 2) mixture-mean positions (m) at t + h and (B,) sigma_m (m, per-axis 1-sigma).

    forecast_accel_std: the white acceleration (m/s^2) the spread assumes over the horizon
    (None: the filter's own ``accel_std``)."""
    mu = st[:, MU]
    qa = s.accel_std if forecast_accel_std is None else forecast_accel_std
    q = qa**2 * h**4 * 0.25
    var = np.zeros(st.shape[0])
    xy = np.empty((st.shape[0], 2))
    for k, (cp, cv, c00, c01, c11, csp, csv) in enumerate(
        ((WX, WVX, WX00, WX01, WX11, SX, SXV), (WY, WVY, WY00, WY01, WY11, SY, SYV))
    ):
        fw = st[:, cp] + st[:, cv] * h
        vw = st[:, c00] + 2.0 * h * st[:, c01] + h * h * st[:, c11] + q
        fs = st[:, csp]
        vs = st[:, csv] + s.stand_std**2 * h
        m = mu * fw + (1.0 - mu) * fs
        xy[:, k] = m
        var += mu * (vw + (fw - m) ** 2) + (1.0 - mu) * (vs + (fs - m) ** 2)
    return xy, s.spread_scale * np.sqrt(0.5 * var)
