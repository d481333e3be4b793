"""The tracking-quality gate's cases and how one is measured.

Each case is the first ``frames`` frames of a committed sample session (``sample_sessions/``,
re-rendered by ``python -m pipeline.sim.samples``) run through the whole `Pipeline` with one
parameter set, and scored against the session's ground truth (radius 0.5 m, ground truth
outside the image don't-care) by `pipeline.metrics.tracking.evaluate`. ``expected.json`` beside
this file holds the recorded MOTA / IDF1 / HOTA of every case; ``tests/quality/test_gate.py``
fails when a figure moves by more than ``TOLERANCE``. A change that moves them on purpose (new
defaults, a re-rendered sample, a better tracker) re-records with one command::

    .venv/bin/python -m tests.quality.record
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from pipeline.config import Params
from pipeline.detect.profiles import load_profile
from pipeline.metrics.tracking import evaluate, load_ground_truth, session_fov
from pipeline.runner import run_session

REPO = Path(__file__).resolve().parents[2]
EXPECTED = Path(__file__).with_name("expected.json")
METRICS = ("mota", "idf1", "hota")
#: allowed drift of each figure (absolute): well above run-to-run and machine noise (the
#: pipeline is deterministic; only float rounding differs across machines), well below what
#: a rule change moves on these sessions
TOLERANCE = 0.01
RADIUS_M = 0.5


@dataclass(frozen=True)
class Case:
    """``frames`` first frames of ``sample_sessions/<session>``, with ``params``: "default"
    (``Params()``, the package defaults, default predictor) or a bundled profile's name
    (predictor off: tracking figures do not depend on it)."""

    session: str
    frames: int
    params: str

    @property
    def name(self) -> str:
        return f"{self.session}[:{self.frames}]/{self.params}"


CASES: tuple[Case, ...] = (
    Case("lab", 120, "default"),
    Case("lab", 120, "dissertation"),
    Case("corridor", 120, "default"),
)


def case_params(case: Case) -> Params:
    if case.params == "default":
        return Params()
    p = load_profile(case.params)
    return Params.model_validate({**p.model_dump(mode="json"), "predictor": {"kind": "none"}})


def measure(case: Case) -> dict[str, float]:
    """MOTA / IDF1 / HOTA of one case (fractions)."""
    folder = REPO / "sample_sessions" / case.session
    run = run_session(folder, case_params(case), limit=case.frames)
    if run.n_frames != case.frames:
        raise ValueError(f"{folder} has {run.n_frames} frames, the case needs {case.frames}")
    tracks = pd.DataFrame(run.tracks, columns=["t", "frame", "id", "x", "y"])
    tracks = tracks.astype({"t": float, "frame": int, "id": int, "x": float, "y": float})
    gt_csv = folder / "ground_truth.csv"
    gt = load_ground_truth(gt_csv)
    gt = gt[gt["frame"] < case.frames]
    s = evaluate(tracks, gt, RADIUS_M, session_fov(gt_csv))
    return {m: round(float(getattr(s, m)), 4) for m in METRICS}


def load_expected() -> dict[str, dict[str, float]]:
    data: dict[str, dict[str, float]] = json.loads(EXPECTED.read_text())["cases"]
    return data
