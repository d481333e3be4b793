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

    def __post_init__(self) -> None:
        """Arrays as float64 (lists accepted); a `ValueError` naming the field unless t, x, y
        (and vx, vy when given) are 1-D of one length >= 1 and t strictly increases."""
        names = ("t", "x", "y", "vx", "vy")
        arrays = [getattr(self, k) for k in names]
        if (arrays[3] is None) != (arrays[4] is None):
            raise ValueError("History: give both vx and vy, or neither")
        n = -1
        for k, a in zip(names, arrays, strict=True):
            if a is None:
                continue
            if not (isinstance(a, np.ndarray) and a.dtype == np.float64):
                a = np.asarray(a, dtype=np.float64)
                object.__setattr__(self, k, a)
            if n < 0:
                n = a.shape[0] if a.ndim == 1 else 0
                if n < 1:
                    raise ValueError(f"History.t: shape {a.shape}, expected (N,) with N >= 1 rows")
            elif a.shape != (n,):
                raise ValueError(f"History.{k}: shape {a.shape}, expected ({n},) like t")
        t = self.t
        if n > 1 and not (t[1:] > t[:-1]).all():
            i = int(np.flatnonzero(~(t[1:] > t[:-1]))[0]) + 1
            raise ValueError(
                f"History.t: row {i} ({float(t[i])!r} s) is not after row {i - 1} "
                f"({float(t[i - 1])!r} s); "
                "t must strictly increase"
            )


class Predictor(Protocol):
    """Anything that forecasts positions: ``predict(histories) -> (N, 2)`` array of (x, y) in m."""

    name: str
    horizon_s: float

    def predict(self, histories: Sequence[History]) -> NDArray[np.float64]: ...
