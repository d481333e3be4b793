"""Data produced by the detection front-end (frozen dataclasses; units in the field docs)."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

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
    band: the band it came from; cluster_index: index into `DetectionResult.candidates`
    (blue) or `DetectionResult.red_clusters` (red). liveness: frame-to-frame change of the
    echo pattern (grey levels, `LivenessParams`), None when not measured (liveness off, or no
    previous frame).
    """

    x: float
    y: float
    n_points: int
    extent_m: float
    box_m: MetreBox
    band: Band = "blue"
    cluster_index: int = -1
    liveness: float | None = None


@dataclass(frozen=True)
class Removal:
    """A candidate cluster removed by a filter, with the reason (e.g. "extent<0.2m", "warmup",
    "consolidated into 3", "exclusion")."""

    cluster: Cluster
    stage: str
    reason: str


class LazyLayers:
    """Per-frame (H, W) layers made on first access and then kept.

    Built from ``name=array`` (already made) or ``name=callable`` (made by calling it with no
    arguments). Two threads asking at once may both make a layer; they get equal arrays.
    """

    __slots__ = ("_made", "_makers")

    def __init__(self, **layers: NDArray[Any] | Callable[[], NDArray[Any]]) -> None:
        self._made: dict[str, NDArray[Any]] = {}
        self._makers: dict[str, Callable[[], NDArray[Any]]] = {}
        for name, value in layers.items():
            if callable(value):
                self._makers[name] = value
            else:
                self._made[name] = value

    def get(self, name: str) -> NDArray[Any]:
        """The layer ``name`` (KeyError if it was never given)."""
        out = self._made.get(name)
        if out is None:
            out = self._makers[name]()
            self._made[name] = out
        return out

    def made(self, name: str) -> bool:
        """Whether the layer has been made already (for tests)."""
        return name in self._made


@dataclass(frozen=True)
class DetectionResult:
    """Every layer of one frame's detection, as the dashboard draws it.

    Arrays are (H, W): ``blurred`` uint8, ``otsu_mask``/``foreground``/``red_mask``/``blue_mask``/
    ``candidate_mask`` bool, ``scores`` uint8 in [0, score_max]. The five bool masks are
    properties made on first access from ``blurred``, ``scores`` and the candidate pixels
    (`LazyLayers`), so a result that is kept but never drawn holds two (H, W) arrays, not seven.
    """

    frame_index: int
    t: float
    blurred: NDArray[np.uint8] = field(repr=False)
    otsu_threshold: float
    scores: NDArray[np.uint8] = field(repr=False)
    red_clusters: tuple[Cluster, ...]
    occlusion_boxes: tuple[PixelBox, ...]
    candidates: tuple[Cluster, ...]
    removed: tuple[Removal, ...]
    detections: tuple[Detection, ...]
    warming_up: bool
    timings_ms: Mapping[str, float] = field(default_factory=dict)
    layers: LazyLayers = field(default_factory=LazyLayers, repr=False, compare=False)

    @property
    def otsu_mask(self) -> NDArray[np.bool_]:
        """Pixels of ``blurred`` strictly above ``otsu_threshold``, bool (H, W)."""
        return self.layers.get("otsu_mask")

    @property
    def foreground(self) -> NDArray[np.bool_]:
        """``otsu_mask`` with the near field zeroed, bool (H, W)."""
        return self.layers.get("foreground")

    @property
    def red_mask(self) -> NDArray[np.bool_]:
        """Red band (s >= red_min), bool (H, W)."""
        return self.layers.get("red_mask")

    @property
    def blue_mask(self) -> NDArray[np.bool_]:
        """Blue band (blue_min <= s < red_min), bool (H, W)."""
        return self.layers.get("blue_mask")

    @property
    def candidate_mask(self) -> NDArray[np.bool_]:
        """Blue pixels left for candidate selection after the boundary filter, bool (H, W)."""
        return self.layers.get("candidate_mask")
