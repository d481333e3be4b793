"""Echo liveness of a cluster: how much its echo pattern changed since the previous frame.

A walker's echo decorrelates between frames (random phases: a person moves, or sways while
standing, by far more than a quarter wavelength in 0.25 s); a static reflector's does not
(notes.md "Sensor physics": static objects keep nearly fixed phases). The display normalises
each frame to its maximum, which can shift every grey level of a frame alike; subtracting the
cluster's median change cancels that.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from pipeline.detect.types import Cluster


def pixel_liveness(
    rows: NDArray[np.integer], cols: NDArray[np.integer], blurred: NDArray[np.uint8], previous: NDArray[np.uint8]
) -> float | None:
    """Mean absolute deviation (grey levels) of ``blurred - previous`` (uint8 (H, W) each) over
    the pixels (rows, cols) (N,) each, about its median; None when there are no pixels."""
    if rows.size == 0:
        return None
    d = blurred[rows, cols].astype(np.int16) - previous[rows, cols].astype(np.int16)
    return float(np.mean(np.abs(d - np.median(d))))


def clusters_liveness(
    clusters: Sequence[Cluster], blurred: NDArray[np.uint8], previous: NDArray[np.uint8] | None
) -> float | None:
    """`pixel_liveness` over the union of the clusters' pixels; None without a previous frame."""
    if previous is None or not clusters:
        return None
    if len(clusters) == 1:
        return pixel_liveness(clusters[0].rows, clusters[0].cols, blurred, previous)
    rows = np.concatenate([c.rows for c in clusters])
    cols = np.concatenate([c.cols for c in clusters])
    return pixel_liveness(rows, cols, blurred, previous)
