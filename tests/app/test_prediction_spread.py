"""The +1 s forecast's spread reaches the stored results the dashboard draws (issue 22 item 6)."""

from __future__ import annotations

from pathlib import Path

from app.results import frame_result_dict
from app.schemas import FrameResultOut
from pipeline import Params, Pipeline, open_session

LAB = Path(__file__).resolve().parents[2] / "sample_sessions" / "lab"


def test_default_predictor_spread_is_stored_and_validates() -> None:
    frames = open_session(str(LAB))
    params = Params()
    assert params.predictor.kind == "imm"  # the default gives a spread
    pipe = Pipeline(frames.sensor, params)
    stored = []
    for i, frame in enumerate(frames):
        if i >= 60:
            break
        d = frame_result_dict(pipe.process(frame))
        FrameResultOut.model_validate(d)  # the schema the API serves accepts it
        stored.extend(d["predictions"])
    assert stored, "60 frames of the lab sample gave no forecast"
    sigmas = [p["sigma_m"] for p in stored]
    assert all(isinstance(s, float) and 0.0 < s < 2.0 for s in sigmas), sigmas[:5]


def test_predictors_without_a_spread_store_none() -> None:
    frames = open_session(str(LAB))
    params = Params.model_validate({"predictor": {"kind": "cv"}})
    pipe = Pipeline(frames.sensor, params)
    seen = 0
    for i, frame in enumerate(frames):
        if i >= 40:
            break
        for p in frame_result_dict(pipe.process(frame))["predictions"]:
            assert p["sigma_m"] is None
            seen += 1
    assert seen > 0
