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
        n = len(histories)
        out = np.empty((n, 2))
        if n == 0:
            return out
        # per history: x, y, vx, vy of the last row (one list each, then array maths)
        rows = np.empty((n, 4))
        for i, hist in enumerate(histories):
            if hist.vx is not None and hist.vy is not None:
                rows[i] = (hist.x[-1], hist.y[-1], hist.vx[-1], hist.vy[-1])
                continue
            t2 = hist.t[-2:].tolist()
            x2 = hist.x[-2:].tolist()
            y2 = hist.y[-2:].tolist()
            if len(t2) == 2 and 0.0 < t2[1] - t2[0] <= self.max_gap_s:
                dt = t2[1] - t2[0]
                rows[i] = (x2[1], y2[1], (x2[1] - x2[0]) / dt, (y2[1] - y2[0]) / dt)
            else:
                rows[i] = (x2[-1], y2[-1], 0.0, 0.0)
        out[:, 0] = rows[:, 0] + rows[:, 2] * self.horizon_s
        out[:, 1] = rows[:, 1] + rows[:, 3] * self.horizon_s
        return out

    def predict_table(self, table: TrackTable) -> NDArray[np.float64]:
        """(N, 2) causal prediction for every row of a table (same rule as :meth:`predict`)."""
        vx, vy = velocities_of(table, self.max_gap_s)
        return np.stack([table.x + vx * self.horizon_s, table.y + vy * self.horizon_s], axis=1)


class StayPutPredictor:
    """x(t + h) = x(t): the last position (the no-forecast reference)."""

    name = "stay"

    def __init__(self, horizon_s: float = 1.0) -> None:
        self.horizon_s = float(horizon_s)

    def predict(self, histories: Sequence[History]) -> NDArray[np.float64]:
        """(N, 2) last positions (m)."""
        out = np.empty((len(histories), 2))
        for i, h in enumerate(histories):
            out[i] = (h.x[-1], h.y[-1])
        return out

    def predict_table(self, table: TrackTable) -> NDArray[np.float64]:
        """(N, 2) each row's own position."""
        return np.stack([table.x, table.y], axis=1)
