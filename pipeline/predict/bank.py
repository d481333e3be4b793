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

import numpy as np
from numpy.typing import NDArray

from pipeline.predict.cache import StateCache, state_key, tail_keys
from pipeline.predict.dataset import TrackTable, segment_starts
from pipeline.predict.imm import NCOL, IMMSettings, imm_forecast, imm_init, imm_step_ll
from pipeline.predict.types import History

FloatArray = NDArray[np.float64]


def bank_init(t: FloatArray, x: FloatArray, y: FloatArray, members: Sequence[IMMSettings]) -> FloatArray:
    """(B, K * NCOL + K) states after a first measurement (equal weights)."""
    k = len(members)
    parts = [imm_init(t, x, y, m) for m in members]
    return np.concatenate(parts + [np.zeros((t.shape[0], k))], axis=1)


def bank_step(st: FloatArray, t: FloatArray, x: FloatArray, y: FloatArray,
              members: Sequence[IMMSettings], forget: float) -> FloatArray:
    """One row for B tracks (see :func:`pipeline.predict.imm.imm_step`)."""
    k = len(members)
    out = np.empty_like(st)
    lw = st[:, k * NCOL :] * forget
    for j, m in enumerate(members):
        sub, ll, reset = imm_step_ll(st[:, j * NCOL : (j + 1) * NCOL], t, x, y, m)
        out[:, j * NCOL : (j + 1) * NCOL] = sub
        lw[:, j] += ll
    lw[reset] = 0.0  # every member restarts together (same reset rule)
    out[:, k * NCOL :] = lw - lw.max(axis=1, keepdims=True)
    return out


def bank_forecast(st: FloatArray, h: float, members: Sequence[IMMSettings], spread_scale: float) -> tuple[FloatArray, FloatArray]:
    """(B, 2) weighted-mean positions at t + h and (B,) sigma_m (m, per-axis 1-sigma)."""
    k = len(members)
    lw = st[:, k * NCOL :]
    w = np.exp(lw - lw.max(axis=1, keepdims=True))
    w /= w.sum(axis=1, keepdims=True)
    means = []
    vars_ = []
    for j, m in enumerate(members):
        xy, sg = imm_forecast(st[:, j * NCOL : (j + 1) * NCOL], h, m)
        means.append(xy)
        vars_.append((sg / m.spread_scale) ** 2)
    mean = sum(w[:, j, None] * means[j] for j in range(k))
    var = sum(w[:, j] * (vars_[j] + 0.5 * ((means[j] - mean) ** 2).sum(axis=1)) for j in range(k))
    return np.asarray(mean), spread_scale * np.sqrt(np.asarray(var))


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

    def _init(self, t: FloatArray, x: FloatArray, y: FloatArray) -> FloatArray:
        return bank_init(t, x, y, self.members)

    def _step(self, st: FloatArray, t: FloatArray, x: FloatArray, y: FloatArray) -> FloatArray:
        return bank_step(st, t, x, y, self.members, self.forget)

    def _forecast(self, st: FloatArray) -> tuple[FloatArray, FloatArray]:
        return bank_forecast(st, self.horizon_s, self.members, self.spread_scale)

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
