"""Per-track state cache for online predictors.

The online interface is stateless (``predict(histories)``), but recomputing a filter or an LSTM
over every track's whole history each frame is too slow. Predictors therefore remember the state
reached after each history's last row, keyed by `state_key`: the history's ``key`` (its track)
and that row's exact ``(t, x, y)``, or, for a history without a key, its whole content. On the
next frame a history that extends a remembered row only needs its new rows processed. Two
tracks never share an entry, even when their last rows coincide (two tracks reporting the
same merged detection). Results are identical to processing the history from its start (up to
float rounding), so the cache is an optimisation, not a behaviour. Entries not used for
``keep_calls`` calls are dropped, so memory stays bounded.
"""

from __future__ import annotations

from collections.abc import Hashable
from typing import Generic, TypeVar

import numpy as np

from pipeline.predict.types import History

S = TypeVar("S")
Key = Hashable


def state_key(hist: History, end: int) -> Key:
    """Cache key of the state reached after rows ``0 .. end - 1`` of ``hist`` (1 <= end <= N).

    With ``hist.key``: (key, t, x, y) of row ``end - 1``. Without: the exact bytes of those rows
    of every array (t, x, y and, when present, vx, vy), so only the same history prefix matches.
    """
    i = end - 1
    if hist.key is not None:
        return (hist.key, float(hist.t[i]), float(hist.x[i]), float(hist.y[i]))
    parts = [np.ascontiguousarray(a[:end], dtype=np.float64).tobytes() for a in (hist.t, hist.x, hist.y)]
    if hist.vx is not None and hist.vy is not None:
        parts.append(b"v")
        parts.extend(np.ascontiguousarray(a[:end], dtype=np.float64).tobytes() for a in (hist.vx, hist.vy))
    return b"".join(parts)


def tail_rows(hist: History) -> tuple[list[float], list[float], list[float], Key, Key | None]:
    """The last two rows' t, x, y (lists of 1 or 2 values, one ``tolist`` each) and the
    `state_key` of the whole history and of all but its last row (None for one row); with
    ``hist.key`` the keys are built from those lists (the online hot path)."""
    t2 = hist.t[-2:].tolist()
    x2 = hist.x[-2:].tolist()
    y2 = hist.y[-2:].tolist()
    if hist.key is None:
        n = hist.t.shape[0]
        return t2, x2, y2, state_key(hist, n), (state_key(hist, n - 1) if n >= 2 else None)
    k = hist.key
    last = (k, t2[-1], x2[-1], y2[-1])
    return t2, x2, y2, last, ((k, t2[0], x2[0], y2[0]) if len(t2) == 2 else None)


def tail_keys(hist: History) -> tuple[Key, Key | None]:
    """`state_key` of the whole history and of all but its last row (None for one row)."""
    _, _, _, last, prev = tail_rows(hist)
    return last, prev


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
