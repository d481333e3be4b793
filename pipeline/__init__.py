"""EchoTrack pipeline: detect, track and predict pedestrians in ultrasonic range-azimuth images.

The names a library user needs are importable from here (``from pipeline import Pipeline,
Params, SensorConfig, open_session``); each is loaded from its module on first use, so
``import pipeline`` stays cheap (no OpenCV, no torch) and starts nothing:

- configuration: `Params` (root params: ``detect``, ``tracker``, ``predictor``), `SensorConfig`;
- frames: `Frame`, `open_session` (folder / zip of PNGs), `ArraySource` (arrays in memory),
  `FrameError` (base of every refused-frame error);
- the whole pipeline: `Pipeline` (``process(frame) -> FrameResult``), `FrameResult`,
  `run_session` (offline over a recording);
- the stages alone: `Detection` (what the detector hands the tracker), `Tracker` /
  `TrackerParams` / `Track` (``Tracker(params).update(detections, t)``), `History` /
  `Prediction` / `make_predictor` (a track's history -> its position 1 s later).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

_WHERE = {
    "Params": "pipeline.config",
    "SensorConfig": "pipeline.config",
    "Frame": "pipeline.frames",
    "FrameError": "pipeline.frames",
    "ArraySource": "pipeline.frames",
    "open_session": "pipeline.frames",
    "Pipeline": "pipeline.runner",
    "run_session": "pipeline.runner",
    "FrameResult": "pipeline.types",
    "Prediction": "pipeline.types",
    "Detection": "pipeline.detect.types",
    "Tracker": "pipeline.track.step",
    "TrackerParams": "pipeline.track.params",
    "Track": "pipeline.track.types",
    "History": "pipeline.predict.types",
    "make_predictor": "pipeline.predict.api",
}

__all__ = [
    "ArraySource",
    "Detection",
    "Frame",
    "FrameError",
    "FrameResult",
    "History",
    "Params",
    "Pipeline",
    "Prediction",
    "SensorConfig",
    "Track",
    "Tracker",
    "TrackerParams",
    "make_predictor",
    "open_session",
    "run_session",
]  # the keys of _WHERE (a test checks)

if TYPE_CHECKING:
    from pipeline.config import Params, SensorConfig
    from pipeline.detect.types import Detection
    from pipeline.frames import ArraySource, Frame, FrameError, open_session
    from pipeline.predict.api import make_predictor
    from pipeline.predict.types import History
    from pipeline.runner import Pipeline, run_session
    from pipeline.track.params import TrackerParams
    from pipeline.track.step import Tracker
    from pipeline.track.types import Track
    from pipeline.types import FrameResult, Prediction


def __getattr__(name: str) -> Any:
    where = _WHERE.get(name)
    if where is None:
        raise AttributeError(f"module 'pipeline' has no attribute {name!r}")
    value = getattr(importlib.import_module(where), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
