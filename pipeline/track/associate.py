"""Data association: greedy global nearest neighbour and globally optimal assignment.

Both take a cost matrix of shape (T, D) (tracks x detections) and a boolean mask of the same
shape saying which pairs are inside the gate, and return matched ``(track, detection)`` index
pairs, each index used at most once.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment

F64 = NDArray[np.float64]
Pairs = list[tuple[int, int]]


def pairwise_distances(a: F64, b: F64) -> F64:
    """Euclidean distances (m) between points ``a`` (T, 2) and ``b`` (D, 2): shape (T, D)."""
    if a.shape[0] == 0 or b.shape[0] == 0:
        return np.zeros((a.shape[0], b.shape[0]))
    diff = a[:, None, :] - b[None, :, :]
    return np.asarray(np.sqrt(np.einsum("tdk,tdk->td", diff, diff)), dtype=np.float64)


def greedy_nearest(cost: F64, valid: NDArray[np.bool_]) -> Pairs:
    """Greedy global nearest neighbour: all valid pairs sorted by cost, taken one to one.

    Ties are broken by (track, detection) index order, so the result is deterministic.
    """
    ti, di = np.nonzero(valid)
    if ti.size == 0:
        return []
    order = np.lexsort((di, ti, cost[ti, di]))
    used_t: set[int] = set()
    used_d: set[int] = set()
    pairs: Pairs = []
    for k in order:
        t, d = int(ti[k]), int(di[k])
        if t in used_t or d in used_d:
            continue
        used_t.add(t)
        used_d.add(d)
        pairs.append((t, d))
    return sorted(pairs)


def optimal_assignment(cost: F64, valid: NDArray[np.bool_]) -> Pairs:
    """Minimum-total-cost one-to-one assignment among valid pairs (Hungarian / JV).

    Invalid pairs get a cost larger than any sum of valid ones, and any such pair the solver
    returns is dropped, so the matching is optimal among gated pairs and maximal in size first.
    """
    if cost.size == 0 or not valid.any():
        return []
    big = float(np.abs(cost[valid]).sum() + 1.0) * 2.0
    c = np.where(valid, cost, big)
    rows, cols = linear_sum_assignment(c)
    return [(int(r), int(k)) for r, k in zip(rows, cols, strict=True) if valid[r, k]]
