"""Parameters of the trackers (nearest = dissertation III.C; kalman = Discussion V.B-C).

`TrackerParams.kind` selects the implementation; each kind has its own sub-model so that the
dissertation's values (``nearest``) and the tuned predictive tracker (``kalman``) never share a
knob by accident. ``TrackerParams.protect_radius_m`` is the protection radius of the active kind.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from pipeline.paramsbase import ParamsModel
from pipeline.tune.space import tune_space


class _Kind(ParamsModel):
    """Strict, assignment-validated params (`pipeline.paramsbase.ParamsModel`)."""


class NearestParams(_Kind):
    """Greedy global nearest neighbour from the last seen centroid (dissertation III.C)."""

    gate_min_m: float = Field(
        default=0.0, ge=0.0, le=10.0, description="lower edge of the gate (m)"
    )
    gate_m: float = Field(
        default=1.2, gt=0.0, le=10.0, description="upper edge of the gate (m per frame)", json_schema_extra=tune_space(0.4, 2.0)
    )
    confirm_hits: int = Field(default=2, ge=1, le=100, description="consecutive hits to confirm", json_schema_extra=tune_space(1, 5))
    max_misses: int = Field(
        default=4, ge=0, le=100, description="consecutive misses tolerated; the next one retires", json_schema_extra=tune_space(1, 10)
    )
    max_coast_s: float = Field(
        default=3.0, gt=0.0, le=600.0,
        description="a track not seen for longer than this (s) is retired, however few frames "
        "that was (a time gap in the recording)",
    )
    protect_radius_m: float = Field(
        default=0.5, ge=0.0, le=5.0, description="PaTS protection disc (m)", json_schema_extra=tune_space(0.3, 1.2)
    )

    @model_validator(mode="after")
    def _gate(self) -> NearestParams:
        if not self.gate_min_m < self.gate_m:
            raise ValueError(f"gate_min_m ({self.gate_min_m}) must be below gate_m ({self.gate_m})")
        return self


class KalmanParams(_Kind):
    """Constant-velocity Kalman filter per track with predictive gating (Discussion V.B-C).

    Units: metres, seconds. Process noise is white acceleration of standard deviation
    ``accel_sigma`` (m/s^2), integrated over each frame's real elapsed time.
    """

    gate: Literal["mahalanobis", "metric"] = Field(
        default="mahalanobis",
        description="gate around the predicted point: chi2 on the innovation or metres",
    )
    gate_chi2: float = Field(
        default=13.8, json_schema_extra=tune_space(4.0, 40.0, log=True),
        gt=0.0,
        le=100.0,
        description="Mahalanobis gate (squared; 13.8 = 99.9 % for 2 dof)",
    )
    gate_m: float = Field(
        default=0.8, gt=0.0, le=10.0, description="metric gate radius around the prediction"
    )
    max_gate_m: float = Field(
        default=1.2, json_schema_extra=tune_space(0.6, 2.0),
        gt=0.0,
        le=10.0,
        description="hard metric cap on any association (both gate kinds)",
    )
    meas_sigma_m: float = Field(
        default=0.12, gt=0.0, le=5.0, description="centroid noise (m, per axis)", json_schema_extra=tune_space(0.04, 0.4, log=True)
    )
    accel_sigma: float = Field(default=1.5, gt=0.0, le=50.0, description="process noise (m/s^2)", json_schema_extra=tune_space(0.3, 6.0, log=True))
    init_speed_sigma: float = Field(
        default=1.0, gt=0.0, le=20.0, description="prior velocity std of a new track (m/s)"
    )
    max_speed: float = Field(
        default=3.0, gt=0.0, le=20.0, description="filter speeds are clipped to this (m/s)"
    )
    coast_speed_halflife_s: float = Field(
        default=0.5,
        ge=0.0,
        le=60.0,
        description="while coasting, the speed halves every this many seconds (0 = pure CV)",
    )
    confirm_hits: int = Field(default=3, ge=1, le=100, description="consecutive hits to confirm", json_schema_extra=tune_space(1, 6))
    min_displacement_m: float = Field(
        default=0.5, json_schema_extra=tune_space(0.0, 1.0),
        ge=0.0,
        le=10.0,
        description="birth-to-now displacement before a tentative gets an ID",
    )
    tentative_max_misses: int = Field(
        default=0,
        ge=0,
        le=100,
        description="misses a tentative survives (0 = consecutive hits needed)",
    )
    tentative_max_age: int = Field(
        default=40, ge=1, le=10000, description="frames a tentative may wait for confirmation"
    )
    max_misses: int = Field(
        default=4, json_schema_extra=tune_space(1, 12),
        ge=0,
        le=100,
        description="consecutive misses a confirmed track coasts; the next retires",
    )
    max_coast_s: float = Field(
        default=3.0,
        gt=0.0,
        le=600.0,
        description="a track not hit for longer than this (s) is retired, however few frames "
        "that was: a time gap in the recording (frames missing for seconds) ends the tracks "
        "instead of coasting them far off on their last velocity",
    )
    report_max_misses: int = Field(
        default=2, json_schema_extra=tune_space(0, 6),
        ge=0,
        le=100,
        description="a coasting track is reported (and scored) only while its misses are at most "
        "this; beyond it the track is kept hidden (its ID survives, it stays protected) until "
        "re-acquired or retired after max_misses",
    )
    reacquire_gate_m: float = Field(
        default=1.2,
        gt=0.0,
        le=10.0,
        description="hard metric gate cap for a track that missed the last frame (re-acquisition"
        " after a gap); never below max_gate_m",
    )
    merge_distance_m: float = Field(
        default=0.0,
        ge=0.0,
        le=5.0,
        description="two confirmed tracks closer than this (m) are one pedestrian: the one with "
        "fewer hits is retired (fragment merging); 0 = off",
    )
    birth_exclusion_m: float = Field(
        default=0.0,
        ge=0.0,
        le=5.0,
        description="no new track from a detection this close to a confirmed track (fragments); 0 = off",
    )
    protect_radius_m: float = Field(
        default=0.7, ge=0.0, le=5.0, description="PaTS protection disc (m)", json_schema_extra=tune_space(0.3, 1.2)
    )
    share_gate_m: float = Field(
        default=0.0,
        ge=0.0,
        le=5.0,
        description="a confirmed track left without a detection may share one already assigned "
        "to another confirmed track if it lies within this distance (m) of its prediction (two "
        "walkers merged into one blob); 0 = off",
    )
    shadow_width_m: float = Field(
        default=0.0,
        ge=0.0,
        le=2.0,
        description="acoustic shadows: a confirmed track whose prediction lies behind a nearer "
        "confirmed track (further from the sensor by more than shadow_depth_m, within this "
        "lateral half-width (m) of the nearer track's line of sight) is expected to miss - the "
        "sensor cannot see through a person. It pays shadow_penalty to take a detection and "
        "never shares one (the occluder's echo is not its walker's); 0 = off",
    )
    shadow_depth_m: float = Field(
        default=0.2,
        ge=0.0,
        le=5.0,
        description="range gap (m) behind a nearer track where its shadow starts",
    )
    shadow_penalty: float = Field(
        default=4.0,
        ge=0.0,
        le=100.0,
        description="association cost added to a shadowed track, in units of the squared "
        "Mahalanobis distance (so shadows need gate 'mahalanobis')",
    )
    share_sigma_m: float = Field(
        default=0.3,
        gt=0.0,
        le=5.0,
        description="measurement noise (m, per axis) of a shared detection's update",
    )
    revive_s: float = Field(
        default=0.0,
        ge=0.0,
        le=600.0,
        description="a retired confirmed track is remembered this long (s); a tentative confirmed "
        "near its last position gets its ID back instead of a new one; 0 = off",
    )
    revive_gate_m: float = Field(
        default=1.0,
        ge=0.0,
        le=10.0,
        description="revival gate (m) between a retired track's last position and the new "
        "track's birth point, widened by revive_speed times the time between them",
    )
    revive_speed: float = Field(
        default=0.5,
        ge=0.0,
        le=10.0,
        description="widening of the revival gate per second of gap (m/s)",
    )
    handover_m: float = Field(
        default=0.0,
        ge=0.0,
        le=5.0,
        description="a tentative born within this distance (m) of a confirmed track slower than "
        "handover_speed takes that track's ID when it is confirmed, and the slow track is retired "
        "(a track that stuck to a static echo while its walker walked off); 0 = off",
    )
    handover_speed: float = Field(
        default=0.3, ge=0.0, le=10.0, description="speed (m/s) below which a track may hand over"
    )
    static_min_points: int = Field(
        default=0,
        ge=0,
        le=1_000_000,
        description="a confirmed track slower than static_speed whose detections average fewer "
        "pixels than this (running mean, n_points) is retired: a sliver of a static echo kept "
        "blue by the track's own protection disc, not a standing walker; 0 = off",
    )
    static_speed: float = Field(
        default=0.2, ge=0.0, le=10.0, description="speed (m/s) below which static_min_points applies"
    )
    live_confirm_level: float = Field(
        default=0.0,
        ge=0.0,
        le=255.0,
        description="a tentative track whose detections' liveness (running mean, weight 0.3 per "
        "hit; needs detect.liveness.enabled) is >= this is confirmed after live_confirm_hits "
        "hits without the min_displacement_m rule: a standing walker's echo is live, a static "
        "reflector's is not; 0 = off",
    )
    live_confirm_hits: int = Field(
        default=4, ge=1, le=100, description="hits a live tentative needs (with live_confirm_level)"
    )
    live_floor: float = Field(
        default=0.0,
        ge=0.0,
        le=255.0,
        description="tracks whose liveness (running mean) is below this are not confirmed, and a "
        "confirmed track slower than static_speed whose liveness falls below it is retired (a "
        "static echo kept blue by the track's own protection disc); 0 = off",
    )
    red_for_tentatives_only: bool = Field(
        default=True,
        description="red-band detections (detect.liveness.red_detections) may only start or "
        "extend tentative tracks, never update a confirmed one: they exist to find walkers who "
        "stood still before any track protected them; once confirmed, the protection disc keeps "
        "the walker blue, and a confirmed track taking a live static echo would lock onto it",
    )
    report_position: Literal["posterior", "detection"] = Field(
        default="posterior",
        description="position reported for a track hit this frame: the filter's posterior or the "
        "detection it took (the filter state is the same either way)",
    )

    @model_validator(mode="after")
    def _gates(self) -> KalmanParams:
        if self.shadow_width_m > 0.0 and self.gate != "mahalanobis":
            raise ValueError(
                "shadow_width_m > 0 needs gate 'mahalanobis': shadow_penalty is in squared "
                f"Mahalanobis units, the {self.gate!r} gate's cost is in metres"
            )
        if self.gate == "metric" and self.gate_m > self.max_gate_m:
            raise ValueError(
                f"metric gate_m ({self.gate_m}) must not exceed max_gate_m ({self.max_gate_m})"
            )
        return self


class TrackerParams(ParamsModel):
    """Tracker selection and settings; `kind` picks the implementation."""


    kind: Literal["nearest", "kalman"] = "kalman"
    nearest: NearestParams = Field(default_factory=lambda: NearestParams())
    kalman: KalmanParams = Field(default_factory=lambda: KalmanParams())

    @property
    def protect_radius_m(self) -> float:
        """Protection radius (m) of the active kind (what PaTS uses on the first frame)."""
        return (
            self.nearest.protect_radius_m
            if self.kind == "nearest"
            else self.kalman.protect_radius_m
        )
