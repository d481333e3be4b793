"""Data produced by the trackers."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

TrackStatus = Literal["confirmed", "coasting"]


@dataclass(frozen=True)
class Track:
    """A confirmed track at one frame.

    id: unique, never reused, numbered on confirmation from 1. t: seconds. x, y: position (m),
    vx, vy: velocity (m/s). status: "confirmed" (hit this frame) or "coasting" (missed, kept).
    hits: total hits, misses: consecutive misses. detection_index: index into the frame's
    detections for the matched detection, or -1 when coasting.
    """

    id: int
    t: float
    x: float
    y: float
    vx: float
    vy: float
    status: TrackStatus
    hits: int
    misses: int
    detection_index: int = -1

    @property
    def v(self) -> float:
        return math.hypot(self.vx, self.vy)


@dataclass(frozen=True)
class TrackOutput:
    """What a tracker step returns besides its state.

    tracks: confirmed tracks (hit or coasting). tentative_xy: (K, 2) positions of unconfirmed
    candidates (m). protected_xy: (P, 2) positions (m) to protect in PaTS on the next frame.
    protect_radius_m: radius of those protection discs.
    """

    tracks: tuple[Track, ...]
    tentative_xy: NDArray[np.float64] = field(repr=False)
    protected_xy: NDArray[np.float64] = field(repr=False)
    protect_radius_m: float
