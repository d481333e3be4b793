"""Density-peak splitting of merged candidate clusters (dissertation II, Wang et al. [2]).

DBSCAN joins pedestrians walking closer than about half a metre into one blue cluster (Fig. 5c,
"cluster merging"); consolidation then keeps one detection for two or three people. The
dissertation's related work names the fix: each person has a dense core, so the peaks of a
kernel density estimate separate them. The blurred frame *is* a Gaussian kernel density of the
echo intensity (sigma 7 px), so its local maxima inside a cluster are those peaks.

`split_cluster` keeps a peak as a separate person when it is at least ``min_separation_m`` from
every stronger kept peak and the image dips between them: the lowest value on the straight
segment between the two peaks (pixels outside the cluster count as 0) is below
``saddle_ratio`` x the weaker peak. The cluster's pixels are then shared out to the nearest
kept peak (Voronoi cells in metres); a cell with fewer than ``min_part_points`` pixels gives its
peak up and its pixels go to the remaining peaks. One cluster in, one or more clusters out
(their pixels partition the input's).
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from pipeline.config import SensorConfig
from pipeline.detect.clusters import make_cluster
from pipeline.detect.params import SplitParams
from pipeline.detect.types import Cluster


def _peaks(patch: NDArray[np.uint8], radius_px: int, floor: int) -> NDArray[np.float64]:
    """Local maxima of ``patch`` (uint8 (h, w), 0 outside the cluster) at least ``floor``:
    pixels equal to the maximum of their (2r+1)^2 window; a plateau gives one peak at the mean
    of its pixels. Returns (K, 3) float rows (row, col, value), strongest first."""
    k = 2 * radius_px + 1
    dil = cv2.dilate(patch, cv2.getStructuringElement(cv2.MORPH_RECT, (k, k)))
    is_peak = ((patch == dil) & (patch >= max(floor, 1))).astype(np.uint8)
    n, labels = cv2.connectedComponents(is_peak, connectivity=8)
    if n <= 1:
        return np.zeros((0, 3))
    rr, cc = np.nonzero(labels)
    lab = labels[rr, cc]
    cnt = np.bincount(lab, minlength=n)[1:].astype(np.float64)
    pr = np.bincount(lab, weights=rr, minlength=n)[1:] / cnt
    pc = np.bincount(lab, weights=cc, minlength=n)[1:] / cnt
    val = np.zeros(n)
    np.maximum.at(val, lab, patch[rr, cc].astype(np.float64))
    out = np.stack([pr, pc, val[1:]], axis=1)
    return out[np.argsort(-out[:, 2], kind="stable")]


def _segment_min(patch: NDArray[np.uint8], a: NDArray[np.float64], b: NDArray[np.float64]) -> float:
    """Lowest value of ``patch`` on the segment from pixel a (row, col) to b, sampled every pixel."""
    n = int(np.ceil(np.hypot(*(b - a)))) + 1
    s = np.linspace(0.0, 1.0, n)
    r = np.rint(a[0] + s * (b[0] - a[0])).astype(np.intp)
    c = np.rint(a[1] + s * (b[1] - a[1])).astype(np.intp)
    return float(patch[r, c].min())


def split_cluster(
    cl: Cluster, blurred: NDArray[np.uint8], sensor: SensorConfig, p: SplitParams
) -> list[Cluster]:
    """Split one candidate cluster at the density peaks of ``blurred`` (uint8 (H, W)).

    Returns ``[cl]`` unchanged when it has one peak (or too few pixels to hold two parts),
    otherwise the parts, strongest peak first; every pixel of ``cl`` is in exactly one part.
    """
    n = cl.n_points
    if n < 2 * p.min_part_points:
        return [cl]
    px = sensor.pixel_size
    b = cl.box_px
    if max(b.width, b.height) * px < p.min_separation_m:
        return [cl]
    lr = (cl.rows - b.row0).astype(np.intp)
    lc = (cl.cols - b.col0).astype(np.intp)
    patch = np.zeros((b.height, b.width), dtype=np.uint8)
    vals = blurred[cl.rows, cl.cols]
    patch[lr, lc] = vals
    top = int(vals.max())
    peaks = _peaks(patch, max(1, int(round(p.peak_radius_m / px))), int(np.ceil(p.min_peak_fraction * top)))
    if peaks.shape[0] < 2:
        return [cl]
    sep_px = p.min_separation_m / px
    kept: list[NDArray[np.float64]] = []
    for pk in peaks:
        ok = True
        for q in kept:
            if np.hypot(pk[0] - q[0], pk[1] - q[1]) < sep_px:
                ok = False
                break
            if _segment_min(patch, pk[:2], q[:2]) >= p.saddle_ratio * min(pk[2], q[2]):
                ok = False
                break
        if ok:
            kept.append(pk)
    if len(kept) < 2:
        return [cl]
    centres = np.array([k[:2] for k in kept])  # (K, 2) rows, cols
    while True:
        d2 = (lr[:, None] - centres[None, :, 0]) ** 2 + (lc[:, None] - centres[None, :, 1]) ** 2
        owner = np.argmin(d2, axis=1)
        counts = np.bincount(owner, minlength=centres.shape[0])
        small = np.flatnonzero(counts < p.min_part_points)
        if small.size == 0:
            break
        # drop the weakest peak among the small cells (peaks are strongest first) and re-share
        centres = np.delete(centres, small[-1], axis=0)
        if centres.shape[0] < 2:
            return [cl]
    parts: list[Cluster] = []
    for k in range(centres.shape[0]):
        sel = owner == k
        parts.append(make_cluster(cl.band, cl.rows[sel], cl.cols[sel], sensor))
    return parts


def split_clusters(
    clusters: list[Cluster], blurred: NDArray[np.uint8], sensor: SensorConfig, p: SplitParams
) -> list[Cluster]:
    """`split_cluster` over a list (order kept: each input's parts where the input was)."""
    if not p.enabled:
        return clusters
    out: list[Cluster] = []
    for cl in clusters:
        out.extend(split_cluster(cl, blurred, sensor, p))
    return out
