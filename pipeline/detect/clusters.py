"""From DBSCAN labels to `Cluster` objects (centroid, oriented extent, boxes) and the extent test."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from pipeline.config import SensorConfig
from pipeline.detect.dbscan import DbscanResult
from pipeline.detect.types import Band, Cluster, MetreBox, PixelBox, Removal
from pipeline.geometry import px_to_m


def oriented_extent(x: NDArray[np.float64], y: NDArray[np.float64]) -> float:
    """Span (m) of points (x, y) along their principal axis (first right-singular vector of the
    centred points, i.e. the top eigenvector of their scatter matrix); 0 for one point."""
    if x.shape[0] < 2:
        return 0.0
    dx = x - x.mean()
    dy = y - y.mean()
    sxx = float(dx @ dx)
    syy = float(dy @ dy)
    sxy = float(dx @ dy)
    # top eigenvector of [[sxx, sxy], [sxy, syy]]
    theta = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)
    proj = dx * np.cos(theta) + dy * np.sin(theta)
    return float(proj.max() - proj.min())


def pixel_box_m(box: PixelBox, sensor: SensorConfig) -> MetreBox:
    """Metre box of a pixel box (pixel edges)."""
    px = sensor.pixel_size
    return MetreBox(
        x0=sensor.fov_x[0] + box.col0 * px,
        y0=sensor.fov_y[0] + box.row0 * px,
        x1=sensor.fov_x[0] + (box.col1 + 1) * px,
        y1=sensor.fov_y[0] + (box.row1 + 1) * px,
    )


def make_cluster(
    band: Band, rows: NDArray[np.int32], cols: NDArray[np.int32], sensor: SensorConfig
) -> Cluster:
    """A `Cluster` of the given pixels (int32 (N,) each, N >= 1)."""
    x, y = px_to_m(rows, cols, sensor)
    box = PixelBox(int(cols.min()), int(rows.min()), int(cols.max()), int(rows.max()))
    return Cluster(
        band=band,
        rows=rows,
        cols=cols,
        x=float(x.mean()),
        y=float(y.mean()),
        extent_m=oriented_extent(x, y),
        box_px=box,
        box_m=pixel_box_m(box, sensor),
    )


def clusters_from_dbscan(res: DbscanResult, band: Band, sensor: SensorConfig) -> list[Cluster]:
    """One `Cluster` per DBSCAN label (core and border points; noise dropped), in label order.

    Centroids, oriented extents and boxes of all clusters are computed at once (segment
    reductions over the points sorted by label); member pixels keep raster order.
    """
    nc = res.n_clusters
    if nc == 0:
        return []
    labels = res.labels
    rows, cols = res.rows, res.cols
    if int(labels.min()) < 0:  # drop noise
        keep = labels >= 0
        labels, rows, cols = labels[keep], rows[keep], cols[keep]
    if nc > 1:
        # stable sort by label keeps raster order inside each cluster (radix sort, int16 keys)
        key = labels.astype(np.int16) if nc < 32767 else labels
        order = np.argsort(key, kind="stable")
        lab = labels[order]
        rows = rows[order]
        cols = cols[order]
        bounds = np.searchsorted(lab, np.arange(nc + 1))
    else:
        lab = labels  # all 0, already in raster order
        bounds = np.array([0, labels.shape[0]])

    def per_point(v: NDArray[np.float64]) -> NDArray[np.float64] | np.float64:
        """Each point's value of the per-cluster ``v`` (the one value when nc == 1)."""
        return v[lab] if nc > 1 else v[0]

    starts = bounds[:-1]
    counts = np.diff(bounds).astype(np.float64)
    x, y = px_to_m(rows, cols, sensor)
    mx = np.add.reduceat(x, starts) / counts
    my = np.add.reduceat(y, starts) / counts
    dx = x - per_point(mx)
    dy = y - per_point(my)
    sxx = np.add.reduceat(dx * dx, starts)
    syy = np.add.reduceat(dy * dy, starts)
    sxy = np.add.reduceat(dx * dy, starts)
    theta = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)
    proj = dx * per_point(np.cos(theta)) + dy * per_point(np.sin(theta))
    extent = np.maximum.reduceat(proj, starts) - np.minimum.reduceat(proj, starts)
    extent[counts < 2] = 0.0
    r0 = np.minimum.reduceat(rows, starts)
    r1 = np.maximum.reduceat(rows, starts)
    c0 = np.minimum.reduceat(cols, starts)
    c1 = np.maximum.reduceat(cols, starts)
    out = []
    for i in range(nc):
        box = PixelBox(int(c0[i]), int(r0[i]), int(c1[i]), int(r1[i]))
        sl = slice(int(bounds[i]), int(bounds[i + 1]))
        out.append(
            Cluster(
                band=band,
                rows=rows[sl],
                cols=cols[sl],
                x=float(mx[i]),
                y=float(my[i]),
                extent_m=float(extent[i]),
                box_px=box,
                box_m=pixel_box_m(box, sensor),
            )
        )
    return out


def extent_filter(
    clusters: Sequence[Cluster], min_extent_m: float, stage: str
) -> tuple[list[Cluster], list[Removal]]:
    """Keep clusters whose oriented extent is >= ``min_extent_m``; the rest become removals."""
    kept: list[Cluster] = []
    removed: list[Removal] = []
    for cl in clusters:
        if cl.extent_m >= min_extent_m - 1e-9:
            kept.append(cl)
        else:
            removed.append(Removal(cl, stage, f"extent<{min_extent_m:g}m"))
    return kept, removed
