"""The package defaults are the recommended settings; the dissertation's method is a preset;
the protection radius is one setting (the tracker's) that does what it says."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pipeline.config import ConfigFileError, Params, SensorConfig
from pipeline.detect import make_profiles
from pipeline.detect.profiles import PROFILE_DIR, list_profiles, load_params_arg, load_profile
from pipeline.detect.step import detect_step, init_detect_state
from pipeline.frames import Frame
from pipeline.track.params import NearestParams, TrackerParams
from tests.track.helpers import run


def test_bundled_profiles_are_what_make_profiles_writes() -> None:
    """The shipped JSON files never drift from the code that defines them (re-run
    ``python -m pipeline.detect.make_profiles`` after changing a default)."""
    for name, make in make_profiles.PROFILES.items():
        assert (PROFILE_DIR / f"{name}.json").read_text(encoding="utf-8") == make(), name
    assert {"dissertation", "tracking_tuned", "sim_tuned"} <= set(list_profiles())


def test_defaults_are_the_recommended_profile() -> None:
    assert load_profile("tracking_tuned") == Params()
    p = Params()
    assert p.tracker.kind == "kalman"
    assert p.detect.split.enabled and p.detect.liveness.red_detections
    assert p.detect.consolidate.radius_m == 0.35


def test_dissertation_preset_is_the_published_method() -> None:
    """III.C: nearest neighbour, gate 0.00-1.20 m, 2 consecutive hits, retired after 4
    consecutive misses, protection 0.5 m; consolidation 1.0 m keeping the largest candidate,
    plain centroid, no splitting / liveness / faint pass; the LSTM predictor at +1 s."""
    d = load_params_arg("dissertation")
    assert d == load_profile("dissertation")
    tr = d.tracker
    assert tr.kind == "nearest" and tr.protect_radius_m == 0.5
    n = tr.nearest
    assert (n.gate_min_m, n.gate_m, n.confirm_hits, n.max_misses) == (0.0, 1.2, 2, 3)
    det = d.detect
    assert (det.consolidate.radius_m, det.consolidate.representative) == (1.0, "largest")
    assert (det.position.centroid, det.position.range_offset_m) == ("mean", 0.0)
    assert not det.split.enabled and not det.liveness.enabled and det.preprocess.faint_ratio == 0.0
    assert not det.boundary.require_foreground
    assert (det.pats.score_max, det.pats.red_min, det.pats.protect_cap, det.pats.warmup_frames) == (10, 5, 4, 4)
    assert (det.red.eps_m, det.red.min_samples, det.red.min_extent_m) == (0.15, 15, 0.3)
    assert d.predictor.kind in ("lstm", "lstm_dissertation") and d.predictor.horizon_s == 1.0


@pytest.mark.parametrize("params", [NearestParams(), load_profile("dissertation").tracker.nearest])
def test_nearest_retires_on_the_fourth_consecutive_miss(params: NearestParams) -> None:
    """Seen on frames 0-2 (confirmed on the 2nd hit), then nothing: it coasts through misses
    1-3 and is gone on the 4th ("retired after 4 consecutive misses")."""
    frames = [[(0.0, 2.0)], [(0.1, 2.0)], [(0.2, 2.0)]] + [[]] * 5
    outs = run(frames, TrackerParams(kind="nearest", nearest=params))
    assert [len(o.tracks) for o in outs] == [0, 1, 1, 1, 1, 1, 0, 0]
    assert [o.tracks[0].misses for o in outs[3:6]] == [1, 2, 3]


def test_params_arg_names_file_or_profile(tmp_path: Path) -> None:
    f = tmp_path / "p.json"
    f.write_text(json.dumps({"tracker": {"kind": "nearest"}}))
    assert load_params_arg(f).tracker.kind == "nearest"
    assert load_params_arg(str(f)).detect == Params().detect
    with pytest.raises(ConfigFileError, match="no bundled profile of that name.*dissertation"):
        load_params_arg("dissertaton")
    with pytest.raises(ConfigFileError, match="cannot read"):
        load_params_arg(tmp_path / "missing.json")


def test_removed_pats_radius_is_refused_with_the_way_out(tmp_path: Path) -> None:
    """detect.pats.protect_radius_m never had an effect inside the pipeline (the tracker's
    radius won); a file that still sets it is refused, naming the field and where it went."""
    f = tmp_path / "old.json"
    f.write_text(json.dumps({"detect": {"pats": {"protect_radius_m": 0.1}}}))
    with pytest.raises(ConfigFileError, match=r"detect\.pats.*protect_radius_m.*0\.1.*tracker\.kalman\.protect_radius_m"):
        load_params_arg(f)


def _capped_share(radius: float, min_radius: float = 0.0) -> float:
    """A static 1.2 m wide bright bar seen for 12 frames with a track protected at its centre:
    the share of the bar's pixels 0.3-0.5 m from the centre still capped (score <= 4)."""
    sensor = SensorConfig()
    params = Params().detect.model_copy(deep=True)
    params.pats.protect_min_radius_m = min_radius
    img = np.zeros((sensor.height, sensor.width), dtype=np.uint8)
    cx, cy = 0.0, 2.0
    col_x = sensor.fov_x[0] + (np.arange(sensor.width) + 0.5) * sensor.pixel_size
    row_y = sensor.fov_y[0] + (np.arange(sensor.height) + 0.5) * sensor.pixel_size
    bar = (np.abs(col_x[None, :] - cx) <= 0.6) & (np.abs(row_y[:, None] - cy) <= 0.1)
    img[bar] = 200
    state = init_detect_state(sensor, params)
    centre = np.array([[cx, cy]])
    for i in range(12):
        state, _ = detect_step(state, Frame(i, 0.25 * i, img, f"f{i}"), params, sensor, centre, radius)
    d = np.hypot(col_x[None, :] - cx, row_y[:, None] - cy)
    ring = bar & (d >= 0.3) & (d <= 0.5)
    return float((state.scores[ring] <= 4).mean())


def test_protection_radius_is_the_one_passed() -> None:
    """0.1 m protects only 0.1 m: the bar 0.3-0.5 m out turns red; 0.6 m keeps it capped.
    protect_min_radius_m raises a small radius, as it says."""
    assert _capped_share(0.1) == 0.0
    assert _capped_share(0.6) == 1.0
    assert _capped_share(0.1, min_radius=0.6) == 1.0


@pytest.mark.parametrize("kind,radius", [("kalman", 0.1), ("nearest", 0.9)])
def test_pipeline_protects_with_the_trackers_radius(kind: str, radius: float) -> None:
    from pipeline.runner import Pipeline

    p = Params().model_copy(deep=True)
    p.tracker.kind = kind  # type: ignore[assignment]
    getattr(p.tracker, kind).protect_radius_m = radius
    p.predictor.kind = "none"
    pipe = Pipeline(SensorConfig(), p)
    assert pipe._protect_radius == radius
    img = np.zeros((SensorConfig().height, SensorConfig().width), dtype=np.uint8)
    pipe.process(Frame(0, 0.0, img, "f0"))
    assert pipe._protect_radius == radius
