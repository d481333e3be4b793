"""The predictor interface: a track's history -> its position ``horizon`` seconds later."""

from __future__ import annotations

from collections.abc import Sequence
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
    """

    t: NDArray[np.float64] = field(repr=False)
    x: NDArray[np.float64] = field(repr=False)
    y: NDArray[np.float64] = field(repr=False)
    vx: NDArray[np.float64] | None = field(default=None, repr=False)
    vy: NDArray[np.float64] | None = field(default=None, repr=False)


class Predictor(Protocol):
    """Anything that forecasts positions: ``predict(histories) -> (N, 2)`` array of (x, y) in m."""

    name: str
    horizon_s: float

    def predict(self, histories: Sequence[History]) -> NDArray[np.float64]: ...
