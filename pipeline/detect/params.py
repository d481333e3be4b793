"""Parameters of the detection front-end (defaults = the dissertation's values, section III.C)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from pipeline.paramsbase import ParamsModel
from pipeline.tune.space import tune_space


class _Stage(ParamsModel):
    """Strict, assignment-validated params (`pipeline.paramsbase.ParamsModel`)."""


class PreprocessParams(_Stage):
    """Gaussian blur + Otsu binarisation and near-field suppression."""

    blur_sigma_px: float = Field(
        default=7.0, ge=0.0, le=50.0, description="Gaussian sigma (pixels)", json_schema_extra=tune_space(3.0, 12.0)
    )
    near_field_m: float = Field(
        default=1.0, ge=0.0, le=10.0, description="range zeroed in the mask (m)"
    )
    near_field_mode: Literal["radial", "rows"] = "radial"
    exact_cv2_blur: bool = Field(
        default=False, description="use cv2.GaussianBlur instead of the equivalent separable filter"
    )
    faint_ratio: float = Field(
        default=0.0, json_schema_extra=tune_space(0.0, 0.9),
        ge=0.0,
        le=0.95,
        description="isolated faint echoes: connected regions of the blurred image above this "
        "share of the Otsu threshold that hold no pixel above it are foreground too (far walkers "
        "whose echo fell below a threshold set by near, bright returns); 0 = off (Otsu only)",
    )
    faint_min_range_m: float = Field(
        default=2.0, ge=0.0, le=20.0, description="faint echoes count only beyond this range (m)"
    )
    faint_min_pixels: int = Field(
        default=200, ge=1, le=20_000, description="smallest faint region (pixels)"
    )
    faint_ghost_m: float = Field(
        default=0.8,
        ge=0.0,
        le=5.0,
        description="a faint region with Otsu foreground in front of it (nearer to the sensor, "
        "inside its azimuth span) within this range (m) is dropped: the floor-bounce ghost "
        "behind a walker, or a target's fainter far side; 0 = no such check",
    )


class PatsParams(_Stage):
    """Per-pixel temporal scoring."""

    score_max: int = Field(default=10, ge=1, le=255)
    red_min: int = Field(
        default=5, ge=1, le=255, description="s >= red_min is the red (persistent) band"
    )
    blue_min: int = Field(default=1, ge=1, le=255, description="blue band is blue_min..red_min-1")
    hold_fraction: float = Field(
        default=0.6, ge=0.0, le=1.0, description="cluster-aware hold share", json_schema_extra=tune_space(0.2, 1.0)
    )
    protect_radius_m: float = Field(
        default=0.5, ge=0.0, le=5.0, description="ID-protection radius (m)"
    )
    protect_min_radius_m: float = Field(
        default=0.0,
        ge=0.0,
        le=5.0,
        description="protection discs are at least this large whatever radius the tracker asks "
        "for (a standing walker's echo is wider than a small tracker disc; the rest of it turns "
        "red and its rim and occlusion box then hide the walker); 0 = the tracker's radius",
    )
    protect_cap: int = Field(
        default=4, ge=0, le=255,
        description="score cap inside protection discs; at red_min or above, protection no longer "
        "keeps tracked people out of the red band (allowed, so red_min can be tuned alone)",
    )
    warmup_frames: int = Field(default=4, ge=0, le=1000)

    @model_validator(mode="after")
    def _bands(self) -> PatsParams:
        if self.red_min > self.score_max:
            raise ValueError(f"red_min ({self.red_min}) must be <= score_max ({self.score_max})")
        if self.blue_min >= self.red_min:
            raise ValueError(f"blue_min ({self.blue_min}) must be below red_min ({self.red_min})")
        return self


class ClusterParams(_Stage):
    """DBSCAN in metres plus the oriented-extent test."""

    eps_m: float = Field(default=0.15, gt=0.0, le=2.0, json_schema_extra=tune_space(0.08, 0.3))
    min_samples: int = Field(default=15, ge=1, le=10000, json_schema_extra=tune_space(5, 40, log=True))
    min_extent_m: float = Field(default=0.3, ge=0.0, le=10.0, json_schema_extra=tune_space(0.1, 0.6))
    algorithm: Literal["grid", "sklearn"] = "grid"


class OcclusionParams(_Stage):
    """Proportional occlusion boxes behind red clusters."""

    enabled: bool = True
    area_factor: float = Field(default=3.0, ge=1.0, le=100.0)
    mask_scores: bool = Field(
        default=True,
        description="also mask the foreground inside boxes (minus red boxes) for scoring",
    )
    straddle: Literal["centred", "bbox"] = Field(
        default="centred", description="horizontal growth of boxes straddling the midline"
    )


class BoundaryParams(_Stage):
    """Object boundary filter: a rim around red structure where blue pixels are dropped."""

    rim_px: int = Field(default=20, ge=0, le=200, json_schema_extra=tune_space(5, 40))
    require_foreground: bool = Field(
        default=False,
        description="candidate pixels must also be foreground in this frame (drops the decaying "
        "trail of blue pixels a mover leaves behind, which drags centroids back and merges "
        "neighbours)",
    )


class SplitParams(_Stage):
    """Density-peak splitting of merged blue candidate clusters (off in the dissertation's
    pipeline; the fix its related work names for Fig. 5c, see `pipeline.detect.split`)."""

    enabled: bool = Field(default=False, description="split candidates at blurred-image peaks")
    peak_radius_m: float = Field(
        default=0.15, gt=0.0, le=2.0,
        description="a peak is the maximum of its (2r+1)^2 window (m)",
    )
    min_separation_m: float = Field(
        default=0.4, gt=0.0, le=5.0, description="peaks closer than this are one person (m)"
    )
    saddle_ratio: float = Field(
        default=0.7, gt=0.0, le=1.0,
        description="two peaks are two people when the image between them dips below this "
        "share of the weaker peak",
    )
    min_peak_fraction: float = Field(
        default=0.3, ge=0.0, le=1.0, description="peaks below this share of the cluster's maximum are ignored"
    )
    min_part_points: int = Field(
        default=150, ge=1, le=100000, description="a part must keep at least this many pixels"
    )

    @model_validator(mode="after")
    def _radius(self) -> SplitParams:
        if self.peak_radius_m > self.min_separation_m:
            raise ValueError(
                f"split.peak_radius_m ({self.peak_radius_m}) must be <= split.min_separation_m "
                f"({self.min_separation_m})"
            )
        return self


class LivenessParams(_Stage):
    """Echo liveness: how much a cluster's echo pattern changes from one frame to the next (off
    in the dissertation's pipeline). A person, even standing, sways by far more than a quarter
    wavelength (2 mm at 40 kHz) between frames, so the speckle of their echo decorrelates;
    a static reflector keeps nearly fixed phases (notes.md "Sensor physics"). The measure is
    the mean absolute deviation, over the cluster's pixels, of the blurred image's change since
    the previous frame after removing the cluster's median change (a global gain change of the
    display's normalisation moves all pixels alike and cancels), in uint8 grey levels."""

    enabled: bool = Field(
        default=False, description="measure every detection's liveness (Detection.liveness)"
    )
    red_detections: bool = Field(
        default=False,
        description="also emit red clusters whose liveness is >= red_min_level as detections "
        "(band 'red'): a pedestrian standing since before any track could protect them has "
        "turned red with the static scene",
    )
    red_min_level: float = Field(
        default=8.0, ge=0.0, le=255.0, description="liveness a red cluster needs to be a detection"
    )
    red_max_extent_m: float = Field(
        default=1.0, gt=0.0, le=10.0,
        description="red clusters larger than this (oriented extent, m) are never detections",
    )

    shadow_margin_m: float = Field(
        default=0.3, ge=0.0, le=5.0,
        description="no red detection from a cluster with a blue detection nearer to the sensor "
        "inside its azimuth span widened by this (m at the detection's range): a walker "
        "passing in front makes a static echo fluctuate; 0 = no such check",
    )

    @model_validator(mode="after")
    def _needs_enabled(self) -> LivenessParams:
        if self.red_detections and not self.enabled:
            raise ValueError("liveness.red_detections needs liveness.enabled")
        return self


class ConsolidateParams(_Stage):
    """In-frame consolidation of candidates whose centroids lie within a radius."""

    radius_m: float = Field(default=1.0, ge=0.0, le=10.0, json_schema_extra=tune_space(0.2, 1.2))
    representative: Literal["largest", "weighted_mean"] = Field(
        default="largest",
        description=(
            "largest: the group's most supported / extended candidate (the dissertation); "
            "weighted_mean: the point-count-weighted mean position of the whole group"
        ),
    )


class PositionParams(_Stage):
    """Where a detection is placed inside its candidate cluster (improvements; defaults = the
    dissertation's plain centroid)."""

    centroid: Literal["mean", "intensity", "foreground"] = Field(
        default="mean",
        description=(
            "mean: mean pixel centre of the cluster; intensity: weighted by the blurred image "
            "(the current echo, not the decaying blue trail); foreground: mean of the cluster "
            "pixels that are foreground in this frame (all pixels when none are)"
        ),
    )
    range_offset_m: float = Field(
        default=0.0, json_schema_extra=tune_space(0.0, 0.2),
        ge=-1.0,
        le=1.0,
        description="move the position this far away from the sensor along the range (the echo "
        "comes from the body's near surface; its centre is further)",
    )


class ExclusionParams(_Stage):
    """Static site exclusion: a PNG mask file and/or polygons in metres."""

    mask_path: str | None = None
    polygons_m: list[list[tuple[float, float]]] = Field(default_factory=list)


class DetectParams(_Stage):
    """All detection stages."""

    preprocess: PreprocessParams = Field(default_factory=PreprocessParams)
    pats: PatsParams = Field(default_factory=PatsParams)
    red: ClusterParams = Field(default_factory=ClusterParams)
    occlusion: OcclusionParams = Field(default_factory=OcclusionParams)
    boundary: BoundaryParams = Field(default_factory=BoundaryParams)
    blue: ClusterParams = Field(default_factory=lambda: ClusterParams(min_extent_m=0.2))
    split: SplitParams = Field(default_factory=SplitParams)
    liveness: LivenessParams = Field(default_factory=LivenessParams)
    consolidate: ConsolidateParams = Field(default_factory=ConsolidateParams)
    position: PositionParams = Field(default_factory=PositionParams)
    exclusion: ExclusionParams = Field(default_factory=ExclusionParams)
