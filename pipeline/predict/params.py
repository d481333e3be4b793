"""Parameters of the +1 s predictor."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field


class PredictorParams(BaseModel):
    """Which predictor runs online in the pipeline."""

    model_config = ConfigDict(extra="forbid")

    kind: Literal["lstm", "cv", "kalman", "none"] = "kalman"
    model_path: str | None = Field(None, description="LSTM checkpoint; None = the shipped default")
    horizon_s: float = Field(1.0, gt=0.0, le=10.0)
