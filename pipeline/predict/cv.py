"""``cv``: constant-velocity extrapolation from the latest velocity estimate."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from pipeline.predict.dataset import DEFAULT_MAX_GAP_S, TrackTable, velocities_of
from pipeline.predict.types import History


class ConstantVelocityPredictor:
    """x(t + h) = x(t) + v(t) h with v the history's latest velocity estimate.

    v is the source's (vx, vy) of the last row when the history has them (the tracker's
    estimate), else the backward difference of the last two rows over their real time step;
    across a time gap (step > max_gap_s) or with a single row there is no difference and v = 0.
    """

    name = "cv"

    def __init__(self, horizon_s: float = 1.0, max_gap_s: float = DEFAULT_MAX_GAP_S) -> None:
        self.horizon_s = float(horizon_s)
        self.max_gap_s = float(max_gap_s)

    def predict(self, histories: Sequence[History]) -> NDArray[np.float64]:
        """(N, 2) positions (m) at t_last + horizon for N histories."""
        out = np.empty((len(histories), 2))
        h = self.horizon_s
        for i, hist in enumerate(histories):
            n = hist.t.shape[0]
            x = float(hist.x[-1])
            y = float(hist.y[-1])
            if hist.vx is not None and hist.vy is not None:
                vx, vy = float(hist.vx[-1]), float(hist.vy[-1])
            elif n >= 2 and 0.0 < hist.t[-1] - hist.t[-2] <= self.max_gap_s:
                dt = float(hist.t[-1] - hist.t[-2])
                vx = (x - float(hist.x[-2])) / dt
                vy = (y - float(hist.y[-2])) / dt
            else:
                vx = vy = 0.0
            out[i, 0] = x + vx * h
            out[i, 1] = y + vy * h
        return out

    def predict_table(self, table: TrackTable) -> NDArray[np.float64]:
        """(N, 2) causal prediction for every row of a table (same rule as :meth:`predict`)."""
        vx, vy = velocities_of(table, self.max_gap_s)
        return np.stack([table.x + vx * self.horizon_s, table.y + vy * self.horizon_s], axis=1)
