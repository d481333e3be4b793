"""Tuning objectives: one number per (params, session), higher is better.

``gt`` (simulated sessions with ``ground_truth.csv``): the tracking metric (HOTA or IDF1 of
`pipeline.metrics.tracking.evaluate`, radius 0.5 m, ground truth outside the image don't-care)
of the run's reported track rows. ``labels`` (real sessions with a labels CSV): the same metric
against the pedestrian-labelled rows, noise from the noise-labelled regions
(`pipeline.tune.labels.score_labels`). Either way the noise-ID share enters as

- a penalty (default): ``value = metric - noise_penalty * noise_id_share``, or
- a constraint (``max_noise_share`` set): ``value = metric`` and the trial is feasible only when
  ``noise_id_share <= max_noise_share`` (Optuna's constrained TPE; the best trial is the best
  feasible one).

`evaluate_session` is the unit of work a trial (or a batch job) sends to a worker: plain data
in, plain data out, so it runs in-process or as a Ray task alike.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pandas as pd

from pipeline.tune.labels import LabelSet, labels_path_for, load_labels, score_labels


@dataclass(frozen=True)
class ObjectiveConfig:
    """What a trial is scored on (module doc). radius_m: match distance (m); noise_radius_m,
    noise_window_s: the size (m) and time half-window (s) of a noise label's region."""

    kind: Literal["gt", "labels"] = "gt"
    metric: Literal["hota", "idf1"] = "hota"
    noise_penalty: float = 0.5
    max_noise_share: float | None = None
    radius_m: float = 0.5
    noise_radius_m: float = 0.5
    noise_window_s: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in ("gt", "labels"):
            raise ValueError(f"objective: kind {self.kind!r}; expected gt or labels")
        if self.metric not in ("hota", "idf1"):
            raise ValueError(f"objective: metric {self.metric!r}; expected hota or idf1")
        if self.noise_penalty < 0:
            raise ValueError(f"objective: noise_penalty must be >= 0, got {self.noise_penalty}")
        if self.max_noise_share is not None and not 0.0 <= self.max_noise_share <= 1.0:
            raise ValueError(f"objective: max_noise_share must be in [0, 1], got {self.max_noise_share}")
        for name in ("radius_m", "noise_radius_m"):
            if getattr(self, name) <= 0:
                raise ValueError(f"objective: {name} must be positive, got {getattr(self, name)}")
        if self.noise_window_s < 0:
            raise ValueError(f"objective: noise_window_s must be >= 0, got {self.noise_window_s}")

    def value(self, metric: float, noise_id_share: float) -> float:
        """The objective from a session's metric and noise-ID share."""
        if self.max_noise_share is not None:
            return metric
        return metric - self.noise_penalty * noise_id_share

    def constraint(self, noise_id_share: float) -> float | None:
        """Optuna constraint (feasible when <= 0), or None in penalty mode."""
        if self.max_noise_share is None:
            return None
        return noise_id_share - self.max_noise_share

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class SessionTarget:
    """A session to score on: its path and, for the labels objective, its labels file."""

    path: str
    labels: str | None = None

    @property
    def name(self) -> str:
        p = Path(self.path)
        return p.stem if p.suffix.lower() == ".zip" else p.name


@dataclass(frozen=True)
class SessionScore:
    """One session scored. value: the objective; metric: HOTA or IDF1; noise_id_share: as the
    objective counts it; details: the other figures (JSON-able); seconds: wall time of the run
    and the scoring."""

    session: str
    value: float
    metric: float
    noise_id_share: float
    details: dict[str, Any] = field(default_factory=dict)
    seconds: float = 0.0


def make_targets(
    sessions: Sequence[str | Path], kind: str, labels: Sequence[str | Path] | None = None
) -> list[SessionTarget]:
    """Check the sessions have what the objective needs and pair them with their labels files.

    gt: each session is a folder with ``ground_truth.csv``. labels: ``labels`` gives one file
    per session (in order) or None for ``SESSION/labels.csv`` (``NAME.labels.csv`` beside a
    zip). Raises ValueError naming the session and the missing file.
    """
    if not sessions:
        raise ValueError("no session given")
    if labels and len(labels) != len(sessions):
        raise ValueError(f"--labels: {len(labels)} file(s) for {len(sessions)} session(s); give one per session")
    out: list[SessionTarget] = []
    for i, s in enumerate(sessions):
        p = Path(s)
        if not p.exists():
            raise ValueError(f"{p}: no such session (a folder of PNGs, a folder with frames/, or a zip)")
        if kind == "gt":
            if not (p / "ground_truth.csv").is_file():
                raise ValueError(
                    f"{p}: no ground_truth.csv (the gt objective needs a simulated session; "
                    "use --objective labels for a labelled real session)"
                )
            out.append(SessionTarget(str(p)))
        elif kind == "labels":
            lab = Path(labels[i]) if labels else labels_path_for(p)
            if not lab.is_file():
                raise ValueError(
                    f"{p}: labels file {lab} not found (CSV t,id,x,y,label next to the session, "
                    "or give --labels FILE)"
                )
            load_labels(lab)  # refuse a bad file before any trial runs
            out.append(SessionTarget(str(p), str(lab)))
        else:
            raise ValueError(f"objective {kind!r}; expected gt or labels")
    return out


def _stamp(path: str) -> tuple[str, int, int]:
    """A cache key that changes when the file does."""
    st = Path(path).stat()
    return path, st.st_mtime_ns, st.st_size


@functools.lru_cache(maxsize=32)
def _ground_truth_cached(key: tuple[str, int, int]) -> pd.DataFrame:
    from pipeline.metrics.tracking import load_ground_truth

    return load_ground_truth(key[0])


@functools.lru_cache(maxsize=32)
def _labels_cached(key: tuple[str, int, int]) -> LabelSet:
    return load_labels(key[0])


def _ground_truth(path: str) -> pd.DataFrame:
    """The ground truth file, read once per worker process while it is unchanged."""
    return _ground_truth_cached(_stamp(path))


def _labels(path: str) -> LabelSet:
    """The labels file, read once per worker process while it is unchanged."""
    return _labels_cached(_stamp(path))


def tracks_frame(rows: list[dict[str, str | int]]) -> pd.DataFrame:
    """Track rows of `pipeline.runner.run_session` as a DataFrame (t, frame, id, x, y floats/ints)."""
    df = pd.DataFrame(rows, columns=["t", "frame", "id", "x", "y", "status"])
    for c in ("t", "x", "y"):
        df[c] = df[c].astype(np.float64)
    for c in ("frame", "id"):
        df[c] = df[c].astype(np.int64)
    return df


def score_tracks(
    tracks: pd.DataFrame,
    frame_t: np.ndarray,
    target: SessionTarget,
    cfg: ObjectiveConfig,
) -> tuple[float, float, dict[str, Any]]:
    """(metric, noise_id_share, details) of a run's track rows on one session.

    tracks: columns t, frame, id, x, y. frame_t: times (s) of the frames that were run (with
    a frame limit, ground truth after the last one is not scored)."""
    if cfg.kind == "gt":
        from pipeline.metrics.tracking import evaluate, session_fov

        gt_csv = Path(target.path) / "ground_truth.csv"
        gt = _ground_truth(str(gt_csv))
        gt = gt[gt["frame"] < len(frame_t)]
        s = evaluate(tracks, gt, cfg.radius_m, session_fov(gt_csv))
        d = s.as_dict()
        keep = ("hota", "idf1", "mota", "deta", "assa", "id_switches", "n_gt_ids", "n_track_ids", "noise_ids", "noise_id_share")
        return float(d[cfg.metric]), s.noise_id_share, {k: d[k] for k in keep}
    if target.labels is None:
        raise ValueError(f"{target.path}: the labels objective needs a labels file")
    ls = score_labels(
        tracks, frame_t, _labels(target.labels), cfg.radius_m, cfg.noise_radius_m, cfg.noise_window_s
    )
    d = asdict(ls)
    return float(d[cfg.metric]), ls.noise_id_share, d


def evaluate_session(
    params_json: str, target: SessionTarget, cfg: ObjectiveConfig, limit: int | None = None
) -> SessionScore:
    """Run the pipeline (no predictor: it does not change tracks) with the params given as
    JSON on one session's first ``limit`` frames (all with None) and score it."""
    from pipeline.config import Params
    from pipeline.runner import run_session

    t0 = time.perf_counter()
    params = Params.model_validate_json(params_json)
    params.predictor.kind = "none"
    times: list[float] = []
    run = run_session(target.path, params, limit=limit, on_result=lambda r: times.append(r.t))
    metric, noise, details = score_tracks(
        tracks_frame(run.tracks), np.asarray(times, dtype=np.float64), target, cfg
    )
    details["frames"] = run.n_frames
    return SessionScore(
        session=target.name,
        value=cfg.value(metric, noise),
        metric=metric,
        noise_id_share=noise,
        details=details,
        seconds=time.perf_counter() - t0,
    )
