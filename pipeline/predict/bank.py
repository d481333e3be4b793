"""``imm``: a bank of walk/stand IMM filters per track with different noise settings, weighted online.

A track's centroid noise depends on the sensor, range and the person (0 to 0.15 m per axis
in the data), and no single setting of a filter is right for all: little smoothing is best
for clean tracks, heavy smoothing for noisy ones. The bank runs K walk/stand IMM filters
(:mod:`pipeline.predict.imm`), member k with its own `IMMSettings` (from light to heavy
smoothing), on every track, and weighs them by their predictive likelihood of the track's
measurements (Magill's multiple-model adaptive estimator): log w_k <- forget * log w_k +
log p_k(z | past), then normalised, so within a few rows the member matching the track's
noise dominates, and ``forget`` < 1 lets the weights follow a track whose noise changes.

Forecast: the weighted mean of the members' forecasts; spread ``sigma_m``: the per-axis
1-sigma of the weighted mixture (members' variances plus the spread of their means), times
the bank's ``spread_scale``. A restart of the filter (gap > reset_gap_s) resets the weights.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from pipeline.predict.cache import StateCache, state_key, tail_keys
from pipeline.predict.dataset import TrackTable, segment_starts
from pipeline.predict.imm import (
    NCOL,
    IMMSettings,
    SettingsArrays,
    imm_forecast,
    imm_init,
    imm_step_ll,
)
from pipeline.predict.types import History

FloatArray = NDArray[np.float64]
FORECAST_ACCEL_STD = 0.5  # m/s^2: the spread's unknown acceleration over the horizon (the tuned kalman's)


def _settings(members: tuple[IMMSettings, ...], b: int, memo: dict[int, SettingsArrays]) -> SettingsArrays:
    got = memo.get(b)
    if got is None:
        got = SettingsArrays.tile(tuple(replace(m, spread_scale=1.0) for m in members), b)
        if len(memo) > 64:
            memo.clear()
        memo[b] = got
    return got


def bank_init(t: FloatArray, x: FloatArray, y: FloatArray, members: tuple[IMMSettings, ...],
              memo: dict[int, SettingsArrays] | None = None) -> FloatArray:
    """(B, K * NCOL + K) states after a first measurement (equal weights): per track the K
    members' IMM states (member k in columns k * NCOL .. (k + 1) * NCOL) then K log-weights."""
    b, k = t.shape[0], len(members)
    s = _settings(members, b, {} if memo is None else memo)
    rep = np.repeat
    st = imm_init(rep(t, k), rep(x, k), rep(y, k), s).reshape(b, k * NCOL)
    return np.concatenate([st, np.zeros((b, k))], axis=1)


def bank_step(st: FloatArray, t: FloatArray, x: FloatArray, y: FloatArray,
              members: tuple[IMMSettings, ...], forget: float,
              memo: dict[int, SettingsArrays] | None = None) -> FloatArray:
    """One row for B tracks (see :func:`pipeline.predict.imm.imm_step`): all B x K member
    filters in one array step, then the weights."""
    b, k = t.shape[0], len(members)
    s = _settings(members, b, {} if memo is None else memo)
    rep = np.repeat
    sub = st[:, : k * NCOL].reshape(b * k, NCOL)
    new, ll, reset = imm_step_ll(sub, rep(t, k), rep(x, k), rep(y, k), s)
    lw = st[:, k * NCOL :] * forget + ll.reshape(b, k)
    lw[reset.reshape(b, k)[:, 0]] = 0.0  # every member restarts together (same reset rule)
    out = np.empty_like(st)
    out[:, : k * NCOL] = new.reshape(b, k * NCOL)
    out[:, k * NCOL :] = lw - lw.max(axis=1, keepdims=True)
    return out


def bank_forecast(st: FloatArray, h: float, members: tuple[IMMSettings, ...], spread_scale: float,
                  memo: dict[int, SettingsArrays] | None = None,
                  forecast_accel_std: float | None = FORECAST_ACCEL_STD) -> tuple[FloatArray, FloatArray]:
    """(B, 2) weighted-mean positions at t + h and (B,) sigma_m (m, per-axis 1-sigma).

    The spread's motion term is the same for every member (``forecast_accel_std``), so a
    member that filters with a high accel_std (the clean-track one) does not claim a wider
    future than a noisy-track one: sigma_m grows with the state uncertainty, i.e. with the
    track's noise and short history."""
    b, k = st.shape[0], len(members)
    s = _settings(members, b, {} if memo is None else memo)
    xy, sg = imm_forecast(st[:, : k * NCOL].reshape(b * k, NCOL), h, s, forecast_accel_std)
    xy = xy.reshape(b, k, 2)
    var = (sg * sg).reshape(b, k)
    lw = st[:, k * NCOL :]
    w = np.exp(lw - lw.max(axis=1, keepdims=True))
    w /= w.sum(axis=1, keepdims=True)
    mean = np.einsum("bk,bkc->bc", w, xy)
    d2 = 0.5 * ((xy - mean[:, None, :]) ** 2).sum(axis=2)
    return mean, spread_scale * np.sqrt((w * (var + d2)).sum(axis=1))


class BankPredictor:
    """The bank of IMM filters (module docstring); ``predict_spread`` adds sigma_m."""

    name = "imm"

    def __init__(self, horizon_s: float, members: Sequence[IMMSettings], forget: float = 0.95,
                 spread_scale: float = 1.0) -> None:
        if not members:
            raise ValueError("bank: expected at least one member setting")
        self.horizon_s = float(horizon_s)
        self.members = tuple(members)
        self.forget = float(forget)
        self.spread_scale = float(spread_scale)
        self._cache: StateCache[FloatArray] = StateCache()
        self._memo: dict[int, SettingsArrays] = {}

    def _init(self, t: FloatArray, x: FloatArray, y: FloatArray) -> FloatArray:
        return bank_init(t, x, y, self.members, self._memo)

    def _step(self, st: FloatArray, t: FloatArray, x: FloatArray, y: FloatArray) -> FloatArray:
        return bank_step(st, t, x, y, self.members, self.forget, self._memo)

    def _forecast(self, st: FloatArray) -> tuple[FloatArray, FloatArray]:
        return bank_forecast(st, self.horizon_s, self.members, self.spread_scale, self._memo)

    def predict_spread(self, histories: Sequence[History]) -> tuple[FloatArray, FloatArray]:
        """(N, 2) positions (m) at t_last + horizon and (N,) sigma_m (m). States are cached
        between calls; histories extending a cached row by one row are stepped together."""
        n = len(histories)
        if n == 0:
            return np.empty((0, 2)), np.empty(0)
        cache = self._cache
        final: list[FloatArray | None] = [None] * n
        warm_i: list[int] = []
        warm_s: list[FloatArray] = []
        cold: list[tuple[int, int, FloatArray | None]] = []
        keys = []
        for i, hist in enumerate(histories):
            key, prev_key = tail_keys(hist)
            keys.append(key)
            s = cache.get(key)
            if s is not None:
                final[i] = s
                continue
            prev = cache.get(prev_key) if prev_key is not None else None
            if prev is not None:
                warm_i.append(i)
                warm_s.append(prev)
                continue
            m = hist.t.shape[0]
            start, s0 = 0, None
            for back in range(m - 3, max(-1, m - 5), -1):
                hit = cache.get(state_key(hist, back + 1))
                if hit is not None:
                    start, s0 = back + 1, hit
                    break
            cold.append((i, start, s0))
        if warm_i:
            t = np.array([histories[i].t[-1] for i in warm_i])
            x = np.array([histories[i].x[-1] for i in warm_i])
            y = np.array([histories[i].y[-1] for i in warm_i])
            new = self._step(np.array(warm_s), t, x, y)
            for j, i in enumerate(warm_i):
                final[i] = new[j]
        for i, start, s0 in cold:  # rare: a new track, or a history the cache lost
            h = histories[i]
            st = self._init(h.t[:1], h.x[:1], h.y[:1]) if s0 is None else s0[None, :]
            for r in range(1 if s0 is None else start, h.t.shape[0]):
                st = self._step(st, h.t[r : r + 1], h.x[r : r + 1], h.y[r : r + 1])
            final[i] = st[0]
        st_all = np.array(final)
        for i in warm_i + [c[0] for c in cold]:
            cache.put(keys[i], st_all[i])
        cache.tick()
        return self._forecast(st_all)

    def predict(self, histories: Sequence[History]) -> FloatArray:
        """(N, 2) positions (m) at t_last + horizon."""
        return self.predict_spread(histories)[0]

    def table_spread(self, table: TrackTable) -> tuple[FloatArray, FloatArray]:
        """(N, 2) causal forecasts and (N,) sigma_m for every row of a table (ids stepped
        together, one array step per row index)."""
        n = len(table)
        xy = np.empty((n, 2))
        sig = np.empty(n)
        if n == 0:
            return xy, sig
        starts = np.flatnonzero(segment_starts(table.code, table.t, np.inf))
        lens = np.append(starts[1:], n) - starts
        st = self._init(table.t[starts], table.x[starts], table.y[starts])
        xy[starts], sig[starts] = self._forecast(st)
        for k in range(1, int(lens.max())):
            act = np.flatnonzero(lens > k)
            rows = starts[act] + k
            st[act] = self._step(st[act], table.t[rows], table.x[rows], table.y[rows])
            xy[rows], sig[rows] = self._forecast(st[act])
        return xy, sig

    def predict_table(self, table: TrackTable) -> FloatArray:
        """(N, 2) causal forecasts for every row."""
        return self.table_spread(table)[0]


class IMMPredictor(BankPredictor):
    """One walk/stand IMM filter (a bank of one member; its own spread_scale applies)."""

    name = "imm1"

    def __init__(self, horizon_s: float = 1.0, settings: IMMSettings | None = None) -> None:
        s = settings or IMMSettings()
        super().__init__(horizon_s, (s,), forget=1.0, spread_scale=s.spread_scale)
        self.settings = s

    def _forecast(self, st: FloatArray) -> tuple[FloatArray, FloatArray]:
        return bank_forecast(st, self.horizon_s, self.members, self.spread_scale, self._memo, None)
