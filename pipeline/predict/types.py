"""The predictor interface: a track's history -> its position ``horizon`` seconds later."""

from __future__ import annotations

from collections.abc import Hashable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class History:
    """One track's observations up to now, oldest first.

    t: (N,) seconds, strictly increasing; x, y: (N,) metres; vx, vy: (N,) m/s or None when the
    source has no velocity estimate. Rows can be separated by time gaps (missed frames); the
    predictor decides how to treat them and must never treat a gap as continuous motion.

    key: the track's identity across ``predict`` calls (e.g. its track ID), so an online
    predictor can continue the state it reached for this track on the previous call instead of
    re-running the whole history. Different tracks must have different keys. None: the history
    is identified by its whole content (exact, but a history cut to a sliding window then starts
    cold every call).
    """

    t: NDArray[np.float64] = field(repr=False)
    x: NDArray[np.float64] = field(repr=False)
    y: NDArray[np.float64] = field(repr=False)
    vx: NDArray[np.float64] | None = field(default=None, repr=False)
    vy: NDArray[np.float64] | None = field(default=None, repr=False)
    key: Hashable | None = None


class Predictor(Protocol):
    """Anything that forecasts positions: ``predict(histories) -> (N, 2)`` array of (x, y) in m."""

    name: str
    horizon_s: float

    def predict(self, histories: Sequence[History]) -> NDArray[np.float64]: ...
