"""Parameters of the +1 s predictor."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field

from pipeline.paramsbase import ParamsModel

# training losses and best-epoch rules of `pipeline.predict.train` (here, torch-free, so the
# command-line parser can offer them without importing torch)
LOSSES = ("mse", "distance", "softhit", "mdn")
SELECT = ("loss", "hit")
# the shipped model (`lstm` with no model_path); defined here so torch-free code can find it
DEFAULT_MODEL_PATH = Path(__file__).with_name("default_lstm.pt")


class PredictorParams(ParamsModel):
    """Which predictor runs online in the pipeline, and the baselines' settings.

    kind: "lstm" (the shipped or a given checkpoint), "cv" (constant velocity), "kalman"
    (constant-velocity Kalman filter over the history) or "none" (no prediction).
    max_gap_s: a step longer than this between two rows of a track is a time gap (missed
    frames); 0.375 s = 1.5 frames at 4 Hz. Sequences are split there and never treated as
    continuous. An LSTM checkpoint carries the value it was trained with, and ``lstm`` refuses
    a different one (like a different ``horizon_s``). kalman_accel_std (m/s^2) and kalman_meas_std (m) are the baseline filter's
    white-acceleration process noise and centroid measurement noise; kalman_reset_gap_s: a gap
    longer than this restarts the filter.
    """

    kind: Literal["lstm", "cv", "kalman", "none"] = "lstm"
    model_path: str | None = Field(default=None, description="LSTM checkpoint; None = the shipped default")
    horizon_s: float = Field(default=1.0, gt=0.0, le=10.0)
    max_gap_s: float = Field(default=0.375, gt=0.0, le=60.0, description="longer steps are gaps (s)")
    kalman_accel_std: float = Field(default=4.0, gt=0.0, le=100.0, description="m/s^2")
    kalman_meas_std: float = Field(default=0.2, gt=0.0, le=10.0, description="m")
    kalman_reset_gap_s: float = Field(default=2.0, gt=0.0, le=600.0, description="s")
