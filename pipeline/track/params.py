"""Parameters of the trackers (nearest = dissertation III.C; kalman = Discussion V.B-C)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field


class TrackerParams(BaseModel):
    """Tracker selection and settings; `kind` picks the implementation."""

    model_config = ConfigDict(extra="forbid")

    kind: Literal["nearest", "kalman"] = "kalman"
    gate_m: float = Field(1.2, gt=0.0, le=10.0, description="association gate (m per frame)")
    confirm_hits: int = Field(2, ge=1, le=100, description="consecutive hits to confirm")
    max_misses: int = Field(4, ge=0, le=100, description="consecutive misses tolerated")
    protect_radius_m: float = Field(0.5, ge=0.0, le=5.0)
