"""The result of one frame through the whole pipeline."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

from pipeline.detect.types import DetectionResult
from pipeline.track.types import Track


@dataclass(frozen=True)
class Prediction:
    """A +horizon forecast for one track: position (m) at t + horizon_s.

    sigma_m: the forecast's spread, a per-axis 1-sigma (m) of an isotropic Gaussian around
    (x, y) from the predictor's own uncertainty (the imm filter's mixture covariance); the
    circle of radius 2.45 sigma_m holds the true position about 95 % of the time. None when
    the predictor has no spread (cv, kalman, stay, the LSTMs).
    """

    track_id: int
    x: float
    y: float
    horizon_s: float
    sigma_m: float | None = None


@dataclass(frozen=True)
class FrameResult:
    """Everything the dashboard draws and the CSVs hold for one frame.

    index: frame index in the session; t: seconds since the first frame; name: frame file name.
    detection: all detection layers; tracks: the tracker's reported tracks, hit this frame
    (``status == "confirmed"``) or coasting on their prediction (``"coasting"``); predictions:
    track id -> +horizon forecast, for the tracks hit this frame only (empty when prediction
    is off); timings_ms: wall milliseconds per stage ("detect", "track", "predict", ...).
    """

    index: int
    t: float
    name: str
    detection: DetectionResult
    tracks: tuple[Track, ...]
    predictions: Mapping[int, Prediction] = field(default_factory=dict)
    timings_ms: Mapping[str, float] = field(default_factory=dict)
