"""Exact DBSCAN of the True pixels of a mask, on the pixel grid, and the scikit-learn reference.

Points are the pixel centres of a boolean mask (square pixels of ``pixel_size`` metres); two
points are neighbours when their distance is <= ``eps_m`` (a point is its own neighbour, as in
scikit-learn). Pixel offsets are integers, so the neighbourhood is the set of integer offsets
(dy, dx) with ``dy**2 + dx**2 <= K`` where ``K = floor((eps_m / pixel_size)**2)`` computed with a
relative tolerance of 1e-9, so that a distance exactly equal to eps counts as inside (sklearn's
``<=``) even when floating-point rounding says otherwise (0.07 / 0.01 is
7.000000000000001, and differences of metre coordinates carry rounding errors).

Grid algorithm (`algorithm="grid"`):

1. neighbour counts: a point is certainly core when the largest square inside the disc holds
   >= min_samples mask pixels, certainly not core when the square around the disc holds fewer;
   only the points in between get an exact count, summed from an integral image over the
   disc's row strips;
2. core points that are 8-neighbours (distance <= sqrt(2) <= eps) are in the same cluster:
   `cv2.connectedComponents` of the core mask gives fragments;
3. fragments are merged when some pair of their core points is within eps. The closest pair of
   two disjoint fragments always consists of *rim* pixels (core pixels with a non-core
   4-neighbour inside the image): from any other core pixel a unit step towards the other
   point stays in the fragment and is strictly closer. So only rim pixels of fragments whose
   eps-grown bounding boxes overlap are compared (k-d tree queries), then union-find;
4. border points (non-core mask pixels within eps of a core point) join the cluster of their
   nearest core point; among equally near core points the smallest cluster label wins. Nearest
   core points are always rim pixels (same argument), so the answer does not depend on which
   core points a search structure holds.

Cluster labels are numbered 0, 1, ... in raster order of each cluster's first core point;
noise is -1. The reference path (`algorithm="sklearn"`) runs `sklearn.cluster.DBSCAN`
(k-d tree) on the metre coordinates of the pixel centres with eps nudged to
``pixel_size * sqrt(K + 0.5)`` (between the last included and the first excluded integer
squared offset, so the decision never rests on rounding), takes its core points and core
partition, and then applies the same numbering and border rule, so both paths return
identical results whenever the core points and the core partition agree (which the property
tests check against plain scikit-learn).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Literal

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

Algorithm = Literal["grid", "sklearn"]

_TOL = 1e-9


def eps_k(eps_m: float, pixel_size: float) -> int:
    """Largest integer squared pixel offset within ``eps_m`` (ties count as inside)."""
    if eps_m <= 0.0 or pixel_size <= 0.0:
        raise ValueError(f"eps_m ({eps_m}) and pixel_size ({pixel_size}) must be positive")
    q = eps_m / pixel_size
    return int(math.floor(q * q * (1.0 + _TOL) + _TOL))


def reference_eps_m(eps_m: float, pixel_size: float) -> float:
    """The eps (metres) handed to scikit-learn so that it includes exactly the offsets d2 <= K."""
    return pixel_size * math.sqrt(eps_k(eps_m, pixel_size) + 0.5)


@dataclass(frozen=True)
class _Disc:
    """Integer disc d2 <= k: radius, inner square half-side, row strips, max tie multiplicity."""

    k: int
    r: int
    inner: int
    strips: tuple[tuple[int, int, int], ...]  # (dy0, dy1, half_width) with dy0 <= dy1
    max_ties: int


@lru_cache(maxsize=64)
def _disc(k: int) -> _Disc:
    r = math.isqrt(k)
    inner = math.isqrt(k // 2)
    widths = [math.isqrt(k - dy * dy) for dy in range(-r, r + 1)]
    strips: list[tuple[int, int, int]] = []
    start = -r
    for i in range(1, len(widths) + 1):
        if i == len(widths) or widths[i] != widths[i - 1]:
            strips.append((start, -r + i - 1, widths[i - 1]))
            start = -r + i
    ties = np.zeros(k + 1, dtype=np.int64)
    for dy in range(-r, r + 1):
        for dx in range(-r, r + 1):
            d2 = dy * dy + dx * dx
            if d2 <= k:
                ties[d2] += 1
    return _Disc(k=k, r=r, inner=inner, strips=tuple(strips), max_ties=int(ties.max()))


@dataclass(frozen=True)
class DbscanResult:
    """DBSCAN of a mask's pixels, in raster order (the order of ``np.nonzero``).

    rows, cols: int32 (N,) pixel indices; labels: int32 (N,) cluster label or -1 (noise);
    core: bool (N,) core-point flags; n_clusters: number of clusters.
    """

    rows: NDArray[np.int32] = field(repr=False)
    cols: NDArray[np.int32] = field(repr=False)
    labels: NDArray[np.int32] = field(repr=False)
    core: NDArray[np.bool_] = field(repr=False)
    n_clusters: int


class PaddedIntegral:
    """Integral image of a mask padded by ``pad`` zero pixels on every side, so that rectangle
    sums around any pixel within ``pad`` need no clipping."""

    def __init__(self, mask: NDArray[np.bool_], pad: int) -> None:
        padded = cv2.copyMakeBorder(mask.view(np.uint8), pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=0)
        self.flat = cv2.integral(padded, sdepth=cv2.CV_32S).ravel()
        self.stride = mask.shape[1] + 2 * pad + 1
        self.pad = pad

    def base(self, ys: NDArray[np.int64], xs: NDArray[np.int64]) -> NDArray[np.int64]:
        return (ys + self.pad) * self.stride + (xs + self.pad)

    def rect(self, base: NDArray[np.int64], dy0: int, dy1: int, dx0: int, dx1: int) -> NDArray[np.int32]:
        """Sums over rows y+dy0..y+dy1 and columns x+dx0..x+dx1 around each base point."""
        s = self.stride
        f = self.flat
        top, bot = dy0 * s, (dy1 + 1) * s
        left, right = dx0, dx1 + 1
        return f[base + (bot + right)] - f[base + (top + right)] - f[base + (bot + left)] + f[base + (top + left)]

    def strip_sums(
        self, base: NDArray[np.int64], strips: tuple[tuple[int, int, int], ...]
    ) -> NDArray[np.int64]:
        """Sum over the row strips (dy0, dy1, half_width) (columns x-hw..x+hw of rows
        y+dy0..y+dy1) around each base point, (N,): one gather of all corners."""
        st = np.asarray(strips, dtype=np.int64).reshape(-1, 3)
        top = st[:, 0] * self.stride
        bot = (st[:, 1] + 1) * self.stride
        left = -st[:, 2]
        right = st[:, 2] + 1
        offs = np.concatenate((bot + right, top + left, top + right, bot + left))
        vals = self.flat[base[:, None] + offs[None, :]].astype(np.int64)
        k = st.shape[0]
        return vals[:, : 2 * k].sum(axis=1) - vals[:, 2 * k :].sum(axis=1)


_PaddedIntegral = PaddedIntegral


def neighbour_counts(
    mask: NDArray[np.bool_], ys: NDArray[np.int64], xs: NDArray[np.int64], k: int
) -> NDArray[np.int64]:
    """Exact number of mask pixels within the disc d2 <= k around each pixel (ys, xs), (N,)."""
    disc = _disc(k)
    integ = _PaddedIntegral(mask, disc.r)
    base = integ.base(ys, xs)
    return integ.strip_sums(base, disc.strips)


def core_flags(
    mask: NDArray[np.bool_], ys: NDArray[np.int64], xs: NDArray[np.int64], k: int, min_samples: int
) -> NDArray[np.bool_]:
    """Core-point flags of the mask pixels (ys, xs): >= min_samples mask pixels within d2 <= k."""
    n = ys.shape[0]
    if min_samples <= 1:
        return np.ones(n, dtype=bool)
    disc = _disc(k)
    r, a = disc.r, disc.inner
    integ = _PaddedIntegral(mask, r)
    base = integ.base(ys, xs)
    core = integ.rect(base, -a, a, -a, a) >= min_samples
    if r > a:
        idx = np.flatnonzero(~core)
        if idx.size:
            b = base[idx]
            idx = idx[integ.rect(b, -r, r, -r, r) >= min_samples]
            if idx.size:
                core[idx] = integ.strip_sums(base[idx], disc.strips) >= min_samples
    return core


class _UnionFind:
    def __init__(self, n: int) -> None:
        self.parent = list(range(n))

    def find(self, a: int) -> int:
        p = self.parent
        while p[a] != a:
            p[a] = p[p[a]]
            a = p[a]
        return a

    def union(self, a: int, b: int) -> None:
        ra, rb = self.find(a), self.find(b)
        if ra != rb:
            if ra < rb:
                self.parent[rb] = ra
            else:
                self.parent[ra] = rb


def _number_by_first_core(core_labels: NDArray[np.int64]) -> tuple[NDArray[np.int32], int]:
    """Renumber non-negative labels (given in raster order of the core points) 0, 1, ... by
    first appearance."""
    if core_labels.size == 0:
        return np.zeros(0, dtype=np.int32), 0
    run_starts = np.flatnonzero(np.concatenate(([True], core_labels[1:] != core_labels[:-1])))
    run_labels = core_labels[run_starts]
    uniq, first = np.unique(run_labels, return_index=True)
    order = np.argsort(first, kind="stable")
    remap = np.full(int(uniq[-1]) + 1, -1, dtype=np.int32)
    remap[uniq[order]] = np.arange(uniq.shape[0], dtype=np.int32)
    return remap[core_labels], int(uniq.shape[0])


def _assign_borders(
    ys: NDArray[np.int64],
    xs: NDArray[np.int64],
    core: NDArray[np.bool_],
    labels: NDArray[np.int32],
    tree_idx: NDArray[np.int64],
    k: int,
    n_clusters: int = 0,
) -> None:
    """Give each non-core point the label of its nearest core point within d2 <= k (ties: the
    smallest label); ``tree_idx`` are indices of core points that include every possible nearest
    core point. Updates ``labels`` in place. With ``n_clusters`` 1 every core point has label 0,
    so only whether some core point is within eps matters (one neighbour per query)."""
    border = np.flatnonzero(~core)
    if border.size == 0 or tree_idx.size == 0:
        return
    pts = np.column_stack((ys[tree_idx], xs[tree_idx])).astype(np.float64)
    tree = cKDTree(pts)
    q = np.column_stack((ys[border], xs[border])).astype(np.float64)
    if n_clusters == 1:
        dist, _ = tree.query(q, k=1, distance_upper_bound=math.sqrt(k + 0.5))
        labels[border[np.isfinite(dist)]] = 0
        return
    kk = min(_disc(k).max_ties, tree_idx.size)
    dist, nn = tree.query(q, k=kk, distance_upper_bound=math.sqrt(k + 0.5))
    if kk == 1:
        dist = dist[:, None]
        nn = nn[:, None]
    found = np.isfinite(dist[:, 0])
    if not found.any():
        return
    dist = dist[found]
    nn = nn[found]
    d2 = np.rint(np.where(np.isfinite(dist), dist, np.inf) ** 2)
    tie = d2 == d2[:, :1]
    safe_nn = np.where(tie, nn, 0)
    cand = np.where(tie, labels[tree_idx[safe_nn]], np.iinfo(np.int32).max)
    labels[border[found]] = cand.min(axis=1).astype(np.int32)


def _rim_flags(core_img: NDArray[np.uint8]) -> NDArray[np.bool_]:
    """Core pixels with at least one non-core 4-neighbour inside the image."""
    cross = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
    eroded = cv2.erode(core_img, cross, borderType=cv2.BORDER_CONSTANT, borderValue=1)
    return (core_img > 0) & (eroded == 0)


def block_factor(k: int) -> int:
    """Largest block side f such that any two pixels of 8-adjacent f x f blocks are within
    d2 <= k, i.e. 2 * (2f - 1)**2 <= k (1 when even 2 x 2 blocks are too large)."""
    f = 1
    while 2 * (2 * (f + 1) - 1) ** 2 <= k:
        f += 1
    return f


def _block_fragments(
    core_img: NDArray[np.uint8], cy: NDArray[np.int64], cx: NDArray[np.int64], f: int
) -> tuple[int, NDArray[np.int64], NDArray[np.int64]]:
    """Fragments of core pixels: 8-connected components of the f x f blocks holding a core pixel
    (every two core pixels of one fragment are linked by a chain of steps <= eps). Returns the
    number of fragments, each core pixel's fragment and the fragments' pixel boxes (x, y, w, h)."""
    h, w = core_img.shape
    hb, wb = -(-h // f), -(-w // f)
    # block of each core pixel; a block holds a core pixel when some core pixel maps to it
    bidx = (cy // f) * wb + cx // f
    blocks = np.zeros((hb, wb), dtype=np.uint8)
    blocks.ravel()[bidx] = 1
    n, lab, stats, _ = cv2.connectedComponentsWithStatsWithAlgorithm(blocks, 8, cv2.CV_32S, cv2.CCL_GRANA)
    frag = lab.ravel()[bidx].astype(np.int64) - 1
    boxes = stats[1:, :4].astype(np.int64) * f
    return n - 1, frag, boxes


def dbscan_grid(mask: NDArray[np.bool_], k: int, min_samples: int) -> DbscanResult:
    """Exact DBSCAN of the mask's True pixels with the integer neighbourhood d2 <= k.

    Parameters
    ----------
    mask : bool (H, W)
    k : int, largest squared pixel offset counted as a neighbour (see `eps_k`)
    min_samples : int, neighbours (the point itself included) that make a core point
    """
    full = np.ascontiguousarray(mask, dtype=bool)
    bx, by, bw, bh = cv2.boundingRect(full.view(np.uint8))
    if bw == 0 or bh == 0:
        empty = np.zeros(0, dtype=np.int32)
        return DbscanResult(empty, empty, empty, np.zeros(0, dtype=bool), 0)
    # work on the bounding rectangle of the mask (raster order is unchanged by cropping)
    res = _dbscan_grid_dense(np.ascontiguousarray(full[by : by + bh, bx : bx + bw]), k, min_samples)
    return DbscanResult(res.rows + by, res.cols + bx, res.labels, res.core, res.n_clusters)


def dbscan_grid_flat(flat: NDArray[np.int64], width: int, k: int, min_samples: int) -> DbscanResult:
    """`dbscan_grid` of the pixels given by flat indices (row * width + col, ascending, i.e.
    raster order) instead of a mask: same result as `dbscan_grid` of their mask."""
    if flat.size == 0:
        empty = np.zeros(0, dtype=np.int32)
        return DbscanResult(empty, empty, empty, np.zeros(0, dtype=bool), 0)
    ys, xs = np.divmod(flat, width)
    by, y1 = int(ys[0]), int(ys[-1])
    bx, x1 = int(xs.min()), int(xs.max())
    ys -= by
    xs -= bx
    cw = x1 - bx + 1
    m = np.zeros((y1 - by + 1, cw), dtype=bool)
    cflat = ys * cw + xs
    m.ravel()[cflat] = True
    res = _dbscan_grid_dense(m, k, min_samples, cflat, ys, xs)
    return DbscanResult(res.rows + by, res.cols + bx, res.labels, res.core, res.n_clusters)


def _dbscan_grid_dense(
    m: NDArray[np.bool_],
    k: int,
    min_samples: int,
    flat: NDArray[np.int64] | None = None,
    ys: NDArray[np.int64] | None = None,
    xs: NDArray[np.int64] | None = None,
) -> DbscanResult:
    """Grid DBSCAN of the True pixels of ``m``; ``flat`` / ``ys`` / ``xs``: their flat indices
    and coordinates in ``m`` when the caller has them (raster order)."""
    h, w = m.shape
    if flat is None or ys is None or xs is None:
        flat = np.flatnonzero(m)
        ys, xs = np.divmod(flat, w)
    n = ys.shape[0]
    labels = np.full(n, -1, dtype=np.int32)
    core = core_flags(m, ys, xs, k, min_samples)
    core_idx = np.flatnonzero(core)
    if core_idx.size == 0:
        return DbscanResult(ys.astype(np.int32), xs.astype(np.int32), labels, core, 0)
    core_img = np.zeros((h, w), dtype=np.uint8)
    core_flat = flat[core_idx]
    core_img.ravel()[core_flat] = 1
    rim_img = _rim_flags(core_img)
    cy, cx = ys[core_idx], xs[core_idx]
    f = block_factor(k)
    if f >= 2:
        n_frag, frag, boxes = _block_fragments(core_img, cy, cx, f)
    elif k >= 1:
        n_frag, frag_img, stats, _ = cv2.connectedComponentsWithStatsWithAlgorithm(
            core_img, 8 if k >= 2 else 4, cv2.CV_32S, cv2.CCL_GRANA
        )
        frag = frag_img.ravel()[core_flat].astype(np.int64) - 1
        n_frag -= 1
        boxes = stats[1:, :4].astype(np.int64)  # x, y, w, h
    else:
        n_frag = core_idx.size
        frag = np.arange(n_frag, dtype=np.int64)
        boxes = np.column_stack((cx, cy, np.ones_like(cx), np.ones_like(cy)))
    rim_core = rim_img.ravel()[core_flat]
    if n_frag > 1:
        r = math.isqrt(k)
        x0 = boxes[:, 0]
        y0 = boxes[:, 1]
        x1 = x0 + boxes[:, 2] - 1
        y1 = y0 + boxes[:, 3] - 1
        # fragment pairs whose boxes are within r of each other on both axes
        ii, jj = np.nonzero(
            np.triu(
                (x0[:, None] - r <= x1[None, :])
                & (x0[None, :] - r <= x1[:, None])
                & (y0[:, None] - r <= y1[None, :])
                & (y0[None, :] - r <= y1[:, None]),
                k=1,
            )
        )
        if ii.size:
            uf = _UnionFind(n_frag)
            rim_pos = np.flatnonzero(rim_core)
            order = np.argsort(frag[rim_pos], kind="stable")
            rim_pos = rim_pos[order]
            sorted_frag = frag[rim_pos]
            bounds = np.searchsorted(sorted_frag, np.arange(n_frag + 1))
            ry = cy[rim_pos]
            rx = cx[rim_pos]
            bound = math.sqrt(k + 0.5)

            def near(f: int, g: int) -> NDArray[np.float64]:
                """Rim points of fragment f inside fragment g's box grown by r."""
                s0, s1 = bounds[f], bounds[f + 1]
                py = ry[s0:s1]
                px = rx[s0:s1]
                sel = (py >= y0[g] - r) & (py <= y1[g] + r) & (px >= x0[g] - r) & (px <= x1[g] + r)
                return np.column_stack((py[sel], px[sel])).astype(np.float64)

            for a, b in zip(ii.tolist(), jj.tolist(), strict=True):
                if uf.find(a) == uf.find(b):
                    continue
                pa = near(a, b)
                if pa.shape[0] == 0:
                    continue
                pb = near(b, a)
                if pb.shape[0] == 0:
                    continue
                if pa.shape[0] > pb.shape[0]:
                    pa, pb = pb, pa
                dist, _ = cKDTree(pb).query(pa, k=1, distance_upper_bound=bound)
                if np.isfinite(dist).any():
                    uf.union(a, b)
            roots = np.array([uf.find(f) for f in range(n_frag)], dtype=np.int64)
            frag = roots[frag]
    core_labels, n_clusters = _number_by_first_core(frag)
    labels[core_idx] = core_labels
    _assign_borders(ys, xs, core, labels, core_idx[rim_core], k, n_clusters)
    return DbscanResult(ys.astype(np.int32), xs.astype(np.int32), labels, core, n_clusters)


def dbscan_sklearn(
    mask: NDArray[np.bool_], k: int, min_samples: int, pixel_size: float, origin: tuple[float, float]
) -> DbscanResult:
    """Reference: scikit-learn DBSCAN on pixel-centre metre coordinates (see module docstring).

    ``origin`` is (x_min, y_min) of the image in metres; eps is ``pixel_size * sqrt(k + 0.5)``.
    """
    from sklearn.cluster import DBSCAN

    m = np.ascontiguousarray(mask, dtype=bool)
    ys, xs = np.divmod(np.flatnonzero(m), m.shape[1])
    n = ys.shape[0]
    labels = np.full(n, -1, dtype=np.int32)
    core = np.zeros(n, dtype=bool)
    if n == 0:
        return DbscanResult(ys.astype(np.int32), xs.astype(np.int32), labels, core, 0)
    pts = np.column_stack(
        (origin[0] + (xs + 0.5) * pixel_size, origin[1] + (ys + 0.5) * pixel_size)
    )
    eps = pixel_size * math.sqrt(k + 0.5)
    model = DBSCAN(eps=eps, min_samples=min_samples, algorithm="kd_tree").fit(pts)
    core[model.core_sample_indices_] = True
    core_idx = np.flatnonzero(core)
    if core_idx.size == 0:
        return DbscanResult(ys.astype(np.int32), xs.astype(np.int32), labels, core, 0)
    core_labels, n_clusters = _number_by_first_core(model.labels_[core_idx].astype(np.int64))
    labels[core_idx] = core_labels
    _assign_borders(ys, xs, core, labels, core_idx, k)
    return DbscanResult(ys.astype(np.int32), xs.astype(np.int32), labels, core, n_clusters)


def dbscan_mask(
    mask: NDArray[np.bool_],
    eps_m: float,
    min_samples: int,
    pixel_size: float,
    origin: tuple[float, float] = (0.0, 0.0),
    algorithm: Algorithm = "grid",
) -> DbscanResult:
    """DBSCAN of a mask's True pixels with eps in metres; ``algorithm`` picks grid or sklearn.

    The same code path as the pipeline's (`dbscan_flat` of the mask's flat indices)."""
    m = np.asarray(mask, dtype=bool)
    return dbscan_flat(np.flatnonzero(m), (m.shape[0], m.shape[1]), eps_m, min_samples, pixel_size, origin, algorithm)


def dbscan_flat(
    flat: NDArray[np.int64],
    shape: tuple[int, int],
    eps_m: float,
    min_samples: int,
    pixel_size: float,
    origin: tuple[float, float] = (0.0, 0.0),
    algorithm: Algorithm = "grid",
) -> DbscanResult:
    """`dbscan_mask` of the pixels with flat indices ``flat`` (ascending) of an (H, W) image."""
    k = eps_k(eps_m, pixel_size)
    if algorithm == "grid":
        return dbscan_grid_flat(flat, shape[1], k, min_samples)
    if algorithm == "sklearn":
        mask = np.zeros(shape, dtype=bool)
        mask.ravel()[flat] = True
        return dbscan_sklearn(mask, k, min_samples, pixel_size, origin)
    raise ValueError(f"algorithm: unknown DBSCAN algorithm {algorithm!r}, expected grid or sklearn")
