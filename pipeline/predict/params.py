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


class IMMMember(ParamsModel):
    """One walk/stand IMM filter of the ``imm`` bank (`pipeline.predict.imm`)."""

    accel_std: float = Field(gt=0.0, le=100.0, description="walk mode white acceleration (m/s^2)")
    meas_std: float = Field(gt=0.0, le=10.0, description="centroid noise per axis (m)")
    stand_std: float = Field(gt=0.0, le=10.0, description="standing sway (m per sqrt(s))")
    start_vel_std: float = Field(gt=0.0, le=10.0, description="speed a stander may start with (m/s)")
    rate_stop: float = Field(gt=0.0, le=100.0, description="walk -> stand rate (1/s)")
    rate_start: float = Field(gt=0.0, le=100.0, description="stand -> walk rate (1/s)")


# tuned by `python -m pipeline.predict.tune_filters` on the UCY training people (docs/prediction.md)
IMM_MEMBERS: tuple[dict[str, float], ...] = (
    {"accel_std": 0.6501, "meas_std": 0.0028, "stand_std": 0.0052, "start_vel_std": 0.0703, "rate_stop": 0.0249, "rate_start": 3.6889},
    {"accel_std": 0.2812, "meas_std": 0.05, "stand_std": 0.0265, "start_vel_std": 0.0656, "rate_stop": 0.0619, "rate_start": 0.1862},
    {"accel_std": 0.1929, "meas_std": 0.14, "stand_std": 0.0124, "start_vel_std": 0.0352, "rate_stop": 0.2306, "rate_start": 0.4705},
    {"accel_std": 0.4888, "meas_std": 0.1396, "stand_std": 0.01, "start_vel_std": 0.1161, "rate_stop": 0.0867, "rate_start": 3.6889},
    {"accel_std": 0.2, "meas_std": 0.3, "stand_std": 0.01, "start_vel_std": 0.1658, "rate_stop": 0.1769, "rate_start": 2.635},
)


class IMMParams(ParamsModel):
    """The ``imm`` predictor: a bank of walk/stand IMM filters weighted by their likelihood
    (`pipeline.predict.bank`). forget: per-row decay of the members' log-weights;
    spread_scale: calibration factor of sigma_m (95 % of the tuning rows' errors within
    2.45 sigma_m)."""

    members: tuple[IMMMember, ...] = Field(
        default_factory=lambda: tuple(IMMMember(**m) for m in IMM_MEMBERS), min_length=1
    )
    forget: float = Field(default=0.95, gt=0.0, le=1.0)
    spread_scale: float = Field(default=0.669, gt=0.0, le=100.0)


class PredictorParams(ParamsModel):
    """Which predictor runs online in the pipeline, and the baselines' settings.

    kind: "imm" (walk/stand interacting-multiple-model filter, the default: best on real
    motion, docs/prediction.md), "lstm" (the shipped or a given checkpoint), "lstm_dissertation"
    (the dissertation's Table III model, shipped checkpoint or ``model_path``), "cv" (constant
    velocity), "kalman" (constant-velocity Kalman filter over the history), "stay" (the last
    position) or "none" (no prediction). imm: the imm filter's settings.
    max_gap_s: a step longer than this between two rows of a track is a time gap (missed
    frames); 0.375 s = 1.5 frames at 4 Hz. Sequences are split there and never treated as
    continuous. An LSTM checkpoint carries the value it was trained with, and ``lstm`` refuses
    a different one (like a different ``horizon_s``). kalman_accel_std (m/s^2) and kalman_meas_std (m) are the baseline filter's
    white-acceleration process noise and centroid measurement noise; kalman_reset_gap_s: a gap
    longer than this restarts the filter.
    """

    kind: Literal["imm", "lstm", "lstm_dissertation", "cv", "kalman", "stay", "none"] = "imm"
    model_path: str | None = Field(default=None, description="LSTM checkpoint; None = the shipped default")
    horizon_s: float = Field(default=1.0, gt=0.0, le=10.0)
    max_gap_s: float = Field(default=0.375, gt=0.0, le=60.0, description="longer steps are gaps (s)")
    kalman_accel_std: float = Field(default=0.5, gt=0.0, le=100.0, description="m/s^2")
    kalman_meas_std: float = Field(default=0.2, gt=0.0, le=10.0, description="m")
    kalman_reset_gap_s: float = Field(default=2.0, gt=0.0, le=600.0, description="s")
    imm: IMMParams = Field(default_factory=IMMParams)
