"""The engine used as a library (no CLI, no app): bad frames and times are refused before any
state changes, `Pipeline.reset`, params copied and validated on assignment, torch's thread count
left as it was, `History` checked, plain floats out of the trackers."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from pydantic import ValidationError

from pipeline.config import Params, SensorConfig
from pipeline.frames import (
    ArraySource,
    Frame,
    FrameSizeError,
    FrameTimeError,
    FrameTypeError,
    open_session,
)
from pipeline.predict.lstm import LSTMPredictor
from pipeline.predict.types import History
from pipeline.runner import Pipeline
from pipeline.track.params import TrackerParams
from pipeline.track.step import Tracker
from tests.conftest import REPO
from tests.track.helpers import det

LAB = REPO / "sample_sessions" / "lab"


def lab_frames(n: int) -> list[Frame]:
    frames = []
    for f in open_session(LAB):
        frames.append(f)
        if len(frames) == n:
            return frames
    raise AssertionError("the lab sample has too few frames")


def no_predictor() -> Params:
    return Params.model_validate({"predictor": {"kind": "none"}})


@pytest.mark.parametrize("t", [math.nan, math.inf, -math.inf])
def test_a_frame_time_that_is_not_finite_is_refused(t: float) -> None:
    """A NaN time passed every later ordering check (t <= nan is False): the tracks were lost
    and, after an inf, every later frame was refused."""
    with pytest.raises(FrameTimeError, match=r"f\.png: time .* s, expected a finite number of seconds"):
        Frame(index=3, t=t, image=np.zeros((350, 600), np.uint8), name="f.png")
    tracker = Tracker(TrackerParams())
    tracker.update([det(0.0, 2.0)], 0.0)
    with pytest.raises(FrameTimeError, match="tracker: time"):
        tracker.update([det(0.1, 2.0)], t)
    assert tracker.state.t == 0.0  # nothing changed
    tracker.update([det(0.2, 2.0)], 0.25)


def test_array_source_checks_times_and_types_up_front(sensor: SensorConfig) -> None:
    img = np.zeros((350, 600), np.uint8)
    with pytest.raises(FrameTimeError, match=r"times\[1\]: time nan s"):
        ArraySource([img, img], sensor, times=[0.0, math.nan])
    with pytest.raises(FrameTimeError, match=r"times\[2\]: time 0.5 s is not after the previous frame's 0.75 s"):
        ArraySource([img, img, img], sensor, times=[0.0, 0.75, 0.5])
    with pytest.raises(FrameTimeError, match=r"times\[0\]: 'soon' is not a number"):
        ArraySource([img], sensor, times=["soon"])  # type: ignore[list-item]
    with pytest.raises(FrameTypeError, match=r"array\[0\]: image dtype float64, expected uint8 .*scale a \[0, 1\] float"):
        ArraySource([img.astype(np.float64)], sensor)
    with pytest.raises(FrameTypeError, match=r"array\[0\]: image has shape \(\)"):
        ArraySource([np.uint8(3)], sensor)
    assert [f.t for f in ArraySource([img, img], sensor, times=[0, 1])] == [0.0, 1.0]


def test_detection_names_a_colour_or_float_image_and_what_it_expected(sensor: SensorConfig) -> None:
    pipe = Pipeline(sensor, no_predictor())
    with pytest.raises(FrameTypeError, match=r"frame 0: image has shape \(350, 600, 3\), expected a 2-D \(350, 600\) uint8 gray image"):
        pipe.process(Frame(0, 0.0, np.zeros((350, 600, 3), np.uint8)))  # was "600 x 350 px, expected 600 x 350 px"
    with pytest.raises(FrameTypeError, match=r"x\.png: image dtype float32, expected uint8"):
        pipe.process(Frame(0, 0.0, np.zeros((350, 600), np.float32), name="x.png"))  # type: ignore[arg-type]
    with pytest.raises(FrameSizeError, match="image is 350 x 600 px, expected 600 x 350 px"):
        pipe.process(Frame(0, 0.0, np.zeros((600, 350), np.uint8)))


def test_a_refused_frame_leaves_the_pipeline_as_it_was(sensor: SensorConfig) -> None:
    """The detection state used to move on (frame count, scores, previous image) before the
    tracker refused the frame's time."""
    frames = lab_frames(12)
    pipe, ref = Pipeline(sensor, no_predictor()), Pipeline(sensor, no_predictor())
    for f in frames[:10]:
        pipe.process(f)
        ref.process(f)
    before = (pipe.detect_state, pipe.track_state, pipe.predict_state)
    late = Frame(10, frames[2].t, frames[10].image, name="late.png")
    with pytest.raises(FrameTimeError, match=r"late\.png: time 0.5 s is not after the previous frame's 2.249 s"):
        pipe.process(late)
    with pytest.raises(FrameSizeError):
        pipe.process(Frame(10, frames[10].t, np.zeros((10, 10), np.uint8)))
    assert (pipe.detect_state, pipe.track_state, pipe.predict_state) == before
    for f in frames[10:]:  # and it goes on exactly as if nothing had been offered
        a, b = pipe.process(f), ref.process(f)
        assert a.tracks == b.tracks and np.array_equal(a.detection.scores, b.detection.scores)


def test_reset_starts_afresh(sensor: SensorConfig) -> None:
    frames = lab_frames(40)
    pipe = Pipeline(sensor, Params.load(REPO / "pipeline" / "profiles" / "tracking_tuned.json"))
    first = [pipe.process(f) for f in frames]
    assert any(r.tracks for r in first)
    pipe.reset()
    again = [pipe.process(f) for f in frames]  # the clock restarted: no "not after" error
    assert [r.tracks for r in again] == [r.tracks for r in first]
    assert [r.predictions for r in again] == [r.predictions for r in first]


def test_the_pipeline_keeps_its_own_validated_params(sensor: SensorConfig) -> None:
    params = no_predictor()
    pipe = Pipeline(sensor, params)
    params.tracker.kalman.gate_m = 0.5
    assert pipe.params.tracker.kalman.gate_m == 0.8  # a copy: the caller's later edits stay out
    with pytest.raises(ValidationError, match="gate_m"):
        params.tracker.kalman.gate_m = -5.0  # validated on assignment (it was accepted)
    with pytest.raises(ValidationError, match="gate_min_m"):
        params.tracker.nearest.gate_min_m = 2.0  # the cross-field check too (min < max gate)
    assert params.tracker.nearest.gate_min_m == 0.0


def test_the_lstm_puts_torch_thread_count_back() -> None:
    """It used to set torch's process-wide thread count to 1 on every call, for good."""
    lstm = LSTMPredictor.load()
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        t = np.arange(8) * 0.25
        hist = History(t=t, x=0.8 * t, y=np.full(8, 2.0), key=1)
        lstm.predict([hist])
        lstm.predict_sequences([])
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)


def test_history_is_checked_and_takes_lists() -> None:
    h = History(t=[0.0, 0.25, 0.5], x=[0, 1, 2], y=[1, 1, 1])  # type: ignore[arg-type]
    assert h.x.dtype == np.float64 and h.x.tolist() == [0.0, 1.0, 2.0]
    with pytest.raises(ValueError, match=r"History\.x: shape \(2,\), expected \(3,\) like t"):
        History(t=np.arange(3.0), x=np.arange(2.0), y=np.arange(3.0))
    with pytest.raises(ValueError, match=r"History\.t: shape \(0,\), expected \(N,\) with N >= 1 rows"):
        History(t=np.zeros(0), x=np.zeros(0), y=np.zeros(0))
    with pytest.raises(ValueError, match=r"History\.t: row 2 \(0\.25 s\) is not after row 1 \(0\.5 s\)"):
        History(t=np.array([0.0, 0.5, 0.25]), x=np.zeros(3), y=np.zeros(3))
    with pytest.raises(ValueError, match="both vx and vy, or neither"):
        History(t=np.arange(3.0), x=np.zeros(3), y=np.zeros(3), vx=np.zeros(3))


@pytest.mark.parametrize("kind", ["nearest", "kalman"])
def test_trackers_report_plain_floats(kind: str) -> None:
    tracker = Tracker(TrackerParams.model_validate({"kind": kind}))
    out = None
    for k in range(8):
        out = tracker.update([det(np.float64(-1.0 + 0.25 * k), np.float64(2.0))], np.float64(0.25 * k))
    assert out is not None and out.tracks
    tr = out.tracks[0]
    assert all(type(v) is float for v in (tr.t, tr.x, tr.y, tr.vx, tr.vy)), tr


def test_the_package_exports_the_library_names_lazily() -> None:
    """``from pipeline import Pipeline, ...`` instead of nine deep module paths; ``import
    pipeline`` alone loads neither OpenCV nor torch (checked in a fresh interpreter)."""
    import subprocess
    import sys

    import pipeline

    assert sorted(pipeline.__all__) == sorted(pipeline._WHERE)
    for name in pipeline.__all__:
        assert getattr(pipeline, name).__name__ == name, name
    assert "Pipeline" in dir(pipeline)
    with pytest.raises(AttributeError, match="no attribute 'Pipelin'"):
        pipeline.Pipelin  # noqa: B018
    code = "import sys, pipeline; print(sorted(m for m in ('cv2', 'torch', 'numpy') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout


def test_a_refused_assignment_leaves_the_params_as_they_were() -> None:
    """Pydantic marks a field as set before the cross-field check refuses it; an
    ``exclude_unset`` dump (how partial params are merged over a preset) then carried it."""
    from pipeline.detect.params import PatsParams

    pats = PatsParams()
    with pytest.raises(ValidationError):
        pats.red_min = pats.blue_min  # red_min must be above blue_min
    assert pats.red_min == PatsParams().red_min
    assert pats.model_fields_set == set() and pats.model_dump(exclude_unset=True) == {}
    pats.red_min = 6
    assert pats.model_dump(exclude_unset=True) == {"red_min": 6}


def test_odd_number_types_for_times() -> None:
    from fractions import Fraction

    tracker = Tracker(TrackerParams())
    tracker.update([], Fraction(1, 1))
    with pytest.raises(FrameTimeError, match="tracker: time 0.5 s is not after the previous frame's 1 s"):
        tracker.update([], Fraction(1, 2))
    with pytest.raises(FrameTimeError, match="expected a finite number of seconds"):
        tracker.update([], True)  # type: ignore[arg-type]
    tracker.update([], np.float32(1.25))


def test_array_source_refuses_a_channel_count_it_cannot_convert(sensor: SensorConfig) -> None:
    with pytest.raises(FrameTypeError, match=r"array\[1\]: image has shape \(350, 600, 2\), expected .* BGR / BGRA"):
        ArraySource([np.zeros((350, 600), np.uint8), np.zeros((350, 600, 2), np.uint8)], sensor)


def test_viser_quiet_nests_and_restores_the_console() -> None:
    import rich

    from app.viz.quiet import viser_quiet

    console = rich.get_console()
    assert console.quiet is False
    with viser_quiet():
        with viser_quiet():  # nested on one thread: no deadlock
            assert console.quiet is True
        assert console.quiet is True
    assert console.quiet is False
