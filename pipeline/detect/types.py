"""Data produced by the detection front-end (frozen dataclasses; units in the field docs)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

Band = Literal["red", "blue"]


@dataclass(frozen=True)
class PixelBox:
    """Axis-aligned box in pixel indices, inclusive on both ends (col0 <= col1, row0 <= row1)."""

    col0: int
    row0: int
    col1: int
    row1: int

    @property
    def width(self) -> int:
        return self.col1 - self.col0 + 1

    @property
    def height(self) -> int:
        return self.row1 - self.row0 + 1

    def contains(self, other: PixelBox) -> bool:
        return (
            self.col0 <= other.col0
            and self.row0 <= other.row0
            and self.col1 >= other.col1
            and self.row1 >= other.row1
        )


@dataclass(frozen=True)
class MetreBox:
    """Axis-aligned box in metres covering whole pixels: x0 <= x1, y0 <= y1 (pixel edges)."""

    x0: float
    y0: float
    x1: float
    y1: float


@dataclass(frozen=True)
class Cluster:
    """A DBSCAN cluster of pixels of one band.

    Attributes:
        band: "red" (persistent) or "blue" (transient).
        rows, cols: int32 arrays of shape (N,), the member pixels.
        x, y: centroid in metres (mean of the pixel centres).
        extent_m: span along the principal axis (SVD of centred points), metres.
        box_px: tight pixel bounding box; box_m: the same in metres (pixel edges).
    """

    band: Band
    rows: NDArray[np.int32] = field(repr=False)
    cols: NDArray[np.int32] = field(repr=False)
    x: float
    y: float
    extent_m: float
    box_px: PixelBox
    box_m: MetreBox

    @property
    def n_points(self) -> int:
        return int(self.rows.shape[0])


@dataclass(frozen=True)
class Detection:
    """A consolidated pedestrian candidate handed to the tracker.

    x, y: centroid (m); n_points: pixel count; extent_m: oriented extent (m); box_m: bbox (m);
    band: the band it came from; cluster_index: index into `DetectionResult.candidates`.
    """

    x: float
    y: float
    n_points: int
    extent_m: float
    box_m: MetreBox
    band: Band = "blue"
    cluster_index: int = -1


@dataclass(frozen=True)
class Removal:
    """A candidate cluster removed by a filter, with the reason (e.g. "extent<0.2m", "warmup",
    "consolidated into 3", "exclusion")."""

    cluster: Cluster
    stage: str
    reason: str


@dataclass(frozen=True)
class DetectionResult:
    """Every layer of one frame's detection, as the dashboard draws it.

    Arrays are (H, W): ``blurred`` uint8, ``otsu_mask``/``foreground``/``red_mask``/``blue_mask``/
    ``candidate_mask`` bool, ``scores`` uint8 in [0, score_max].
    """

    frame_index: int
    t: float
    blurred: NDArray[np.uint8] = field(repr=False)
    otsu_threshold: float
    otsu_mask: NDArray[np.bool_] = field(repr=False)
    foreground: NDArray[np.bool_] = field(repr=False)
    scores: NDArray[np.uint8] = field(repr=False)
    red_mask: NDArray[np.bool_] = field(repr=False)
    blue_mask: NDArray[np.bool_] = field(repr=False)
    candidate_mask: NDArray[np.bool_] = field(repr=False)
    red_clusters: tuple[Cluster, ...]
    occlusion_boxes: tuple[PixelBox, ...]
    candidates: tuple[Cluster, ...]
    removed: tuple[Removal, ...]
    detections: tuple[Detection, ...]
    warming_up: bool
    timings_ms: dict[str, float] = field(default_factory=dict)
