"""Pydantic models returned by `app.services.Services` and the REST API (see docs/app.md)."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidatorFunctionWrapHandler, field_validator

from pipeline.config import Params, SensorConfig

Label = Literal["pedestrian", "noise", "unsure"]
RunStatus = Literal["queued", "running", "done", "failed", "cancelled"]
RunKind = Literal["batch", "live"]


class _Out(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Health(_Out):
    status: Literal["ok"]
    version: str


class SessionOut(_Out):
    """A session: its frames live on disk, everything else in the database."""

    id: int
    name: str
    source: str = Field(description="'upload', 'stream', 'api' or 'sample:<folder>'")
    sensor: SensorConfig
    created_at: float = Field(description="unix time (s)")
    frame_count: int
    duration_s: float = Field(description="t of the last frame (s); 0 when empty")
    has_ground_truth: bool
    run_count: int
    latest_run_id: int | None = Field(None, description="most recent batch run, if any")
    live_run_id: int | None = Field(
        None, description="the live run still receiving this session's stream (status running), if any"
    )
    last_run_id: int | None = Field(None, description="most recent run of any kind (batch or live), if any")


class SessionCreate(BaseModel):
    """Create an empty session (frames come later through the stream endpoints)."""

    model_config = ConfigDict(extra="forbid")

    name: str = Field(min_length=1, max_length=200)
    sensor: SensorConfig = Field(default_factory=lambda: SensorConfig.model_validate({}))

    @field_validator("sensor", mode="wrap")
    @classmethod
    def _finite_sensor(cls, v: Any, handler: ValidatorFunctionWrapHandler) -> SensorConfig:
        try:
            return handler(v)  # type: ignore[no-any-return]
        except (ArithmeticError, OverflowError) as exc:
            raise ValueError(f"sensor geometry out of range ({exc})") from exc


class FramesInfo(_Out):
    session_id: int
    count: int
    times: list[float] = Field(description="t of each frame (s), index order")
    names: list[str] = Field(
        default_factory=list, description="stored file name of each frame (index order; a stream's ?name=)"
    )


class BoxM(_Out):
    x0: float
    y0: float
    x1: float
    y1: float


class BoxPx(_Out):
    col0: int
    row0: int
    col1: int
    row1: int


class ClusterOut(_Out):
    band: Literal["red", "blue"]
    x: float
    y: float
    n_points: int
    extent_m: float
    box_m: BoxM
    box_px: BoxPx


class RemovalOut(_Out):
    stage: str
    reason: str
    cluster: ClusterOut


class DetectionOut(_Out):
    x: float
    y: float
    n_points: int
    extent_m: float
    box_m: BoxM
    band: Literal["red", "blue"]
    cluster_index: int
    liveness: float | None = Field(
        default=None,
        description="frame-to-frame change of the echo pattern (grey levels); null when not "
        "measured (detect.liveness off, or no previous frame)",
    )


class TrackStateOut(_Out):
    id: int
    t: float
    x: float
    y: float
    vx: float
    vy: float
    v: float
    status: Literal["confirmed", "coasting"]
    hits: int
    misses: int
    detection_index: int


class PredictionOut(_Out):
    track_id: int
    x: float
    y: float
    horizon_s: float
    #: per-axis 1-sigma spread of the forecast in metres (the dashboard draws 2.45 sigma, about
    #: 95 %); None when the predictor gives none (cv, kalman, stay, the LSTMs)
    sigma_m: float | None = None


class FrameResultOut(_Out):
    """One frame's results (the vector layers; pixel layers via `Services.frame_layers`)."""

    index: int
    t: float
    name: str
    otsu_threshold: float
    warming_up: bool
    detections: list[DetectionOut]
    candidates: list[ClusterOut]
    red_clusters: list[ClusterOut]
    removed: list[RemovalOut]
    occlusion_boxes: list[BoxPx]
    tracks: list[TrackStateOut]
    predictions: list[PredictionOut]
    timings_ms: dict[str, float]


class FrameStored(_Out):
    session_id: int
    index: int
    t: float
    name: str
    warnings: list[str] = Field(default_factory=list)
    result: FrameResultOut | None = Field(None, description="present when ?wait=true")


class RunCreate(BaseModel):
    """Start a batch run. ``params`` may be partial (missing fields take defaults); when only
    ``preset`` is given its params are used; with neither, the defaults."""

    model_config = ConfigDict(extra="forbid")

    params: Params | None = None
    preset: str | None = Field(None, max_length=100)
    name: str | None = Field(None, max_length=200)


class RunOut(_Out):
    id: int
    session_id: int
    kind: RunKind
    name: str | None
    status: RunStatus
    done: int = Field(description="frames processed")
    total: int = Field(description="frames to process")
    progress: float = Field(description="done / total in [0, 1]")
    params: dict[str, Any]
    error: str | None
    timings: dict[str, float] = Field(description="wall_s, fps, mean_ms_<stage>, ...")
    created_at: float
    started_at: float | None
    finished_at: float | None


class UploadOut(_Out):
    upload_id: str
    session: SessionOut
    warnings: list[str] = Field(default_factory=list)
    run: RunOut | None = Field(None, description="the run with the default settings started on upload, if any")


class ResultsOut(_Out):
    run_id: int
    start: int
    stop: int
    frames: list[FrameResultOut]


class TrackPoint(_Out):
    frame: int
    t: float
    x: float
    y: float
    vx: float
    vy: float
    v: float
    status: Literal["confirmed", "coasting"]
    x_pred_1s: float | None
    y_pred_1s: float | None


class SuggestionOut(_Out):
    """A label carried to a track of a new run from a labelled track of an earlier run of the
    same session (`Services.carry_labels`). status: ``carried`` (waiting), ``accepted`` (the
    user took it: it is a normal label now), ``changed`` (the user gave the track another
    label)."""

    track_id: int
    label: Label
    source_run_id: int
    source_track_id: int
    overlap: float = Field(description="share of this track's frames within match_radius_m of the source track")
    status: Literal["carried", "accepted", "changed"]
    created_at: float


class TrackOut(_Out):
    id: int
    label: Label | None = Field(description="the user's label (an accepted carried label counts); null when none")
    suggested: SuggestionOut | None = Field(
        None, description="a label carried from an earlier run of the session, waiting to be accepted or changed"
    )
    first_frame: int
    last_frame: int
    t_start: float
    t_end: float
    n_points: int
    n_confirmed: int
    mean_speed: float = Field(description="mean |v| over confirmed points (m/s)")
    path_length_m: float
    points: list[TrackPoint]


class TracksOut(_Out):
    run_id: int
    tracks: list[TrackOut]


class LabelOut(_Out):
    track_id: int
    label: Label
    changed_at: float


class CarryCounts(_Out):
    """Carried labels of one run: carried = suggestions made (any status), pending = still
    waiting, accepted = taken as they were, changed = the user chose another label."""

    carried: int = 0
    pending: int = 0
    accepted: int = 0
    changed: int = 0


class CarryOut(_Out):
    """The outcome of carrying labels to a run (`Services.carry_labels`)."""

    run_id: int
    source_run_ids: list[int] = Field(description="the labelled runs of the session the labels came from")
    match_radius_m: float
    min_overlap: float
    suggestions: list[SuggestionOut] = Field(description="every suggestion of the run (all statuses)")
    counts: CarryCounts


class LabelsOut(_Out):
    run_id: int
    labels: list[LabelOut] = Field(description="current label of each labelled track")
    history: list[LabelOut] | None = Field(None, description="every change, oldest first")
    suggestions: list[SuggestionOut] = Field(
        default_factory=list, description="labels carried from earlier runs (all statuses)"
    )
    carried: CarryCounts = Field(default_factory=CarryCounts)


class AcceptPut(BaseModel):
    """Accept carried labels: the listed tracks, or every pending one when ``track_ids`` is null."""

    model_config = ConfigDict(extra="forbid")

    track_ids: list[int] | None = None


class CarryPost(BaseModel):
    """Carry labels again (pending suggestions are replaced; accepted / changed ones and the
    user's labels stay). ``source_run_ids``: only from these runs (default: every labelled run
    of the session other than this one)."""

    model_config = ConfigDict(extra="forbid")

    source_run_ids: list[int] | None = None


class LabelPut(BaseModel):
    model_config = ConfigDict(extra="forbid")

    label: Label


class LabelsPut(BaseModel):
    model_config = ConfigDict(extra="forbid")

    labels: dict[int, Label]


class PresetOut(_Out):
    name: str
    params: dict[str, Any]
    created_at: float
    updated_at: float


class PresetPut(BaseModel):
    model_config = ConfigDict(extra="forbid")

    params: Params


class ParamsValid(_Out):
    valid: Literal[True]
    params: dict[str, Any] = Field(description="the full, normalised params")


class LabelCounts(_Out):
    tracks: int
    labelled: int
    pedestrian: int
    noise: int
    unsure: int
    unlabelled: int
    labelled_noise_share: float | None = Field(
        description="noise / (pedestrian + noise) of the run's labelled track IDs (unsure and "
        "unlabelled excluded; carried suggestions not yet accepted excluded); null when no track "
        "is labelled pedestrian or noise"
    )
    carried: CarryCounts = Field(default_factory=CarryCounts)


class PredictionScore(_Out):
    rmse_m: float | None
    hit_rate: float | None = Field(description="share of rows with error <= 0.30 m")
    n: int


class MetricsOut(_Out):
    run_id: int
    counts: LabelCounts
    tracking: dict[str, float | int | None] | None = Field(
        description="scores against the session's ground truth (`pipeline.metrics.tracking`); "
        "its gt_noise_id_share = track IDs matched to ground truth in under half of their rows / "
        "all track IDs"
    )
    tracking_note: str | None = None
    prediction: dict[str, PredictionScore] | None = Field(
        None, description="'online' (the run's predictions), 'cv', 'kalman' on pedestrian tracks"
    )
    prediction_note: str | None = None


class ErrorOut(_Out):
    detail: str


# ---- auto-tune --------------------------------------------------------------------------------
TuneObjective = Literal["gt", "labels"]
TuneStatus = Literal["queued", "running", "done", "failed", "cancelled"]


class AutotuneCreate(BaseModel):
    """Start an auto-tune job. objective: ``gt`` (the session's ground truth) or ``labels``
    (its labelled runs); null picks gt when the session has ground truth, else labels.
    trials: the trial budget. metric: what a trial maximises (minus 0.5 x the noise-ID share).
    preset: the preset the trials start from (default: the package defaults). limit: first N
    frames only (null: all)."""

    model_config = ConfigDict(extra="forbid")

    objective: TuneObjective | None = None
    trials: int = Field(20, ge=1, le=500)
    metric: Literal["hota", "idf1"] = "hota"
    preset: str | None = Field(None, max_length=100)
    limit: int | None = Field(None, ge=5, le=200_000)
    seed: int = Field(0, ge=0, le=2**31 - 1)


class TrialOut(_Out):
    """One trial: value (objective; null when it failed), best_so_far (the best complete trial's
    value up to this one), values: the sampled params by dotted path."""

    number: int
    state: str
    value: float | None
    best_so_far: float | None
    objective_noise_share: float | None = Field(
        description="the noise-ID share the objective penalises (value = metric - 0.5 x it): with "
        "objective gt the trial run's gt_noise_id_share; with labels the share of its track IDs "
        "whose scored rows lie mostly in noise-labelled regions (docs/tuning.md)"
    )
    values: dict[str, float]
    error: str | None = None


class AutotuneOut(_Out):
    """An auto-tune job of a session and its progress (history: every trial, for the plot)."""

    id: int
    session_id: int
    objective: TuneObjective
    metric: str
    status: TuneStatus
    budget: int = Field(description="trials asked for")
    trials_done: int
    best_value: float | None
    best_number: int | None
    best_values: dict[str, float] = Field(default_factory=dict)
    history: list[TrialOut] = Field(default_factory=list)
    error: str | None
    preset: str | None = Field(None, description="the preset the trials started from")
    applied_preset: str | None = Field(None, description="set by apply: the preset the best params went to")
    applied_run_id: int | None = Field(None, description="set by apply: the re-run with the best params")
    created_at: float
    finished_at: float | None


class AutotuneApply(BaseModel):
    """Save the best params as preset ``preset`` (default ``autotune-<job id>``) and re-run the
    session with it."""

    model_config = ConfigDict(extra="forbid")

    preset: str | None = Field(None, min_length=1, max_length=64)


class AutotuneApplied(_Out):
    autotune: AutotuneOut
    preset: PresetOut
    run: RunOut


class AutotuneOptions(_Out):
    """What auto-tune can use on a session: ground truth, labelled runs (run id -> labelled
    tracks), and the objective picked when none is given (null: neither is available)."""

    session_id: int
    has_ground_truth: bool
    labelled_runs: dict[int, int]
    default_objective: TuneObjective | None
