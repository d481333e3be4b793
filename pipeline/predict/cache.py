"""Per-track state cache for online predictors.

The online interface is stateless (``predict(histories)``), but recomputing a filter or an LSTM
over every track's whole history each frame is too slow. Predictors therefore remember the state
reached after each history's last row, keyed by that row's exact ``(t, x, y)``; on the next frame a
history that extends a remembered row only needs its new rows processed. Results are identical
to processing the history from its start (up to float rounding), so the cache is an optimisation,
not a behaviour. Entries not used for ``keep_calls`` calls are dropped, so memory stays bounded.
"""

from __future__ import annotations

from typing import Generic, TypeVar

import numpy as np
from numpy.typing import NDArray

S = TypeVar("S")
Key = tuple[float, float, float]


def row_key(t: NDArray[np.float64], x: NDArray[np.float64], y: NDArray[np.float64], i: int) -> Key:
    """Cache key of row ``i`` of a history."""
    return (float(t[i]), float(x[i]), float(y[i]))


class StateCache(Generic[S]):
    """A small generational dict: key -> state, evicting entries unused for ``keep_calls`` calls."""

    def __init__(self, keep_calls: int = 16) -> None:
        self._d: dict[Key, tuple[int, S]] = {}
        self._gen = 0
        self._keep = keep_calls

    def get(self, key: Key) -> S | None:
        hit = self._d.get(key)
        if hit is None:
            return None
        if hit[0] != self._gen:
            self._d[key] = (self._gen, hit[1])
        return hit[1]

    def put(self, key: Key, state: S) -> None:
        self._d[key] = (self._gen, state)

    def tick(self) -> None:
        """Call once per ``predict`` call; evicts stale entries every ``keep_calls`` calls."""
        self._gen += 1
        if self._gen % self._keep == 0:
            old = self._gen - self._keep
            self._d = {k: v for k, v in self._d.items() if v[0] >= old}

    def clear(self) -> None:
        self._d.clear()

    def __len__(self) -> int:
        return len(self._d)
