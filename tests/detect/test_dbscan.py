"""Grid DBSCAN == scikit-learn DBSCAN: core points, partition of core points, valid borders."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from sklearn.cluster import DBSCAN

from pipeline.detect.dbscan import dbscan_grid, dbscan_mask, dbscan_sklearn, eps_k, reference_eps_m

PX = 0.01
ORIGIN = (-3.0, 0.1)


def _partition(labels: np.ndarray, core: np.ndarray) -> set[frozenset[int]]:
    groups: dict[int, set[int]] = {}
    for i in np.flatnonzero(core):
        groups.setdefault(int(labels[i]), set()).add(int(i))
    return {frozenset(g) for g in groups.values()}


def _structured_mask(kind: str, seed: int, h: int, w: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    m = np.zeros((h, w), dtype=np.uint8)
    if kind == "random":
        return rng.random((h, w)) < rng.uniform(0.01, 0.6)
    if kind == "blobs":
        for _ in range(int(rng.integers(1, 6))):
            c = (int(rng.integers(0, w)), int(rng.integers(0, h)))
            cv2.circle(m, c, int(rng.integers(1, 12)), 1, -1)
    elif kind == "lines":
        for _ in range(int(rng.integers(1, 5))):
            p0 = (int(rng.integers(0, w)), int(rng.integers(0, h)))
            p1 = (int(rng.integers(0, w)), int(rng.integers(0, h)))
            cv2.line(m, p0, p1, 1, int(rng.integers(1, 4)))
    elif kind == "rings":
        for _ in range(int(rng.integers(1, 4))):
            c = (int(rng.integers(0, w)), int(rng.integers(0, h)))
            cv2.circle(m, c, int(rng.integers(3, 25)), 1, int(rng.integers(1, 3)))
    elif kind == "dense":
        m[:] = rng.random((h, w)) < 0.9
        m[:, int(rng.integers(0, w)) :: max(1, int(rng.integers(5, 30)))] = 0
    speck = rng.random((h, w)) < rng.uniform(0.0, 0.03)
    return (m > 0) | speck


def _metres(rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    return np.column_stack((ORIGIN[0] + (cols + 0.5) * PX, ORIGIN[1] + (rows + 0.5) * PX))


def _check_borders(res, k: int) -> None:  # type: ignore[no-untyped-def]
    core_idx = np.flatnonzero(res.core)
    for i in np.flatnonzero(~res.core):
        d2 = (res.rows[core_idx] - res.rows[i]) ** 2 + (res.cols[core_idx] - res.cols[i]) ** 2
        near = core_idx[d2 <= k]
        if near.size == 0:
            assert res.labels[i] == -1
        else:
            # attached to a cluster that has a core point within eps: the nearest one
            assert res.labels[i] in set(res.labels[near].tolist())
            dmin = d2[d2 <= k].min()
            nearest = core_idx[d2 == dmin]
            assert res.labels[i] == res.labels[nearest].min()


def test_eps_ties_count_as_inside() -> None:
    assert eps_k(0.15, 0.01) == 225
    assert eps_k(0.055, 0.01) == 30
    assert eps_k(0.1234, 0.01) == 152
    assert eps_k(0.005, 0.01) == 0
    assert 225 < (reference_eps_m(0.15, 0.01) / 0.01) ** 2 < 226


def test_known_answer_two_groups_and_noise() -> None:
    m = np.zeros((40, 60), dtype=bool)
    m[5:10, 5:10] = True  # 25 px block
    m[5:10, 25:30] = True  # 15 px gap (offset 20 columns): separate at eps 0.15 m
    m[30, 50] = True  # isolated -> noise
    res = dbscan_mask(m, 0.15, 15, PX, ORIGIN)
    assert res.n_clusters == 2
    assert set(res.labels[(res.rows < 10) & (res.cols < 10)]) == {0}
    assert set(res.labels[(res.rows < 10) & (res.cols >= 25)]) == {1}
    assert res.labels[(res.rows == 30) & (res.cols == 50)][0] == -1
    # 15 px apart exactly (d = eps) joins them: gap of 14 columns
    m2 = np.zeros((40, 60), dtype=bool)
    m2[5:10, 5:10] = True
    m2[5:10, 24:29] = True  # col 9 -> col 24: 15 px
    assert dbscan_mask(m2, 0.15, 15, PX, ORIGIN).n_clusters == 1


@settings(max_examples=70, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    kind=st.sampled_from(["random", "blobs", "lines", "rings", "dense"]),
    seed=st.integers(0, 2**31 - 1),
    h=st.integers(1, 70),
    w=st.integers(1, 90),
    eps=st.sampled_from([0.15, 0.055, 0.1234, 0.02, 0.012, 0.005, 0.2]),
    min_samples=st.integers(1, 40),
)
def test_grid_matches_sklearn(kind: str, seed: int, h: int, w: int, eps: float, min_samples: int) -> None:
    mask = _structured_mask(kind, seed, h, w)
    k = eps_k(eps, PX)
    res = dbscan_grid(mask, k, min_samples)
    rows, cols = np.nonzero(mask)
    assert np.array_equal(res.rows, rows) and np.array_equal(res.cols, cols)
    if rows.size == 0:
        assert res.n_clusters == 0
        return
    # plain scikit-learn; eps nudged only where eps/px sits exactly on an integer distance
    ties = any(
        math.isclose(math.sqrt(d2), eps / PX, rel_tol=1e-9) for d2 in range(0, k + 2)
    )
    sk_eps = reference_eps_m(eps, PX) if ties else eps
    model = DBSCAN(eps=sk_eps, min_samples=min_samples).fit(_metres(rows, cols))
    sk_core = np.zeros(rows.size, dtype=bool)
    sk_core[model.core_sample_indices_] = True
    assert np.array_equal(res.core, sk_core)
    assert _partition(res.labels, res.core) == _partition(model.labels_, sk_core)
    # border points: labelled iff sklearn labels them, attached to a core point within eps
    assert np.array_equal(res.labels == -1, model.labels_ == -1)
    _check_borders(res, k)
    # the reference path gives exactly the same labels
    ref = dbscan_sklearn(mask, k, min_samples, PX, ORIGIN)
    assert np.array_equal(ref.labels, res.labels) and np.array_equal(ref.core, res.core)


@pytest.mark.parametrize("eps", [0.15, 0.055, 0.1234])
def test_large_dense_mask_matches_reference(eps: float) -> None:
    rng = np.random.default_rng(3)
    m = np.zeros((120, 200), dtype=np.uint8)
    for _ in range(12):
        cv2.ellipse(
            m,
            (int(rng.integers(0, 200)), int(rng.integers(0, 120))),
            (int(rng.integers(5, 40)), int(rng.integers(2, 10))),
            float(rng.uniform(0, 180)),
            0,
            360,
            1,
            -1,
        )
    mask = (m > 0) | (rng.random(m.shape) < 0.003)
    a = dbscan_mask(mask, eps, 15, PX, ORIGIN, "grid")
    b = dbscan_mask(mask, eps, 15, PX, ORIGIN, "sklearn")
    assert a.n_clusters == b.n_clusters > 1
    assert np.array_equal(a.labels, b.labels) and np.array_equal(a.core, b.core)


def test_unknown_algorithm_is_an_error() -> None:
    with pytest.raises(ValueError, match="algorithm"):
        dbscan_mask(np.ones((3, 3), bool), 0.15, 2, PX, ORIGIN, "fast")  # type: ignore[arg-type]
