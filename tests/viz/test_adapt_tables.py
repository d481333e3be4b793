"""Adapters (pipeline results and stored JSON agree) and the GUI tables, on a real pipeline run."""

from __future__ import annotations

import numpy as np
import pytest

from app.results import frame_result_dict
from app.viz import adapt, params_ui, tables
from pipeline.config import Params, SensorConfig
from pipeline.types import FrameResult


def test_stored_json_and_frame_result_draw_the_same(sim_results: list[FrameResult], sensor: SensorConfig) -> None:
    assert any(r.tracks for r in sim_results)
    for r in sim_results:
        a = adapt.view_from_result(r, sensor)
        b = adapt.view_from_json(frame_result_dict(r), sensor)
        assert a.index == b.index and a.t == pytest.approx(b.t)
        assert np.allclose(a.detections, b.detections)
        assert np.allclose(a.red_boxes, b.red_boxes)
        assert np.allclose(a.occlusion_boxes, b.occlusion_boxes)
        assert np.allclose(a.candidate_boxes, b.candidate_boxes)
        assert a.tracks == b.tracks
        assert set(a.predictions) == set(b.predictions)
        for k, v in a.predictions.items():
            assert v == pytest.approx(b.predictions[k])


def test_layer_codes_round_trip(sim_results: list[FrameResult]) -> None:
    r = sim_results[-1]
    back = adapt.decode_layers(adapt.encode_layers(r))
    assert np.array_equal(back.otsu_mask, r.detection.otsu_mask)
    assert np.array_equal(back.red_mask, r.detection.red_mask)
    assert np.array_equal(back.blue_mask, r.detection.blue_mask)


def _fr(i: int, tracks: list[dict[str, float]], preds: list[dict[str, float]] | None = None) -> dict[str, object]:
    return {"index": i, "t": i * 0.25, "detections": [], "tracks": tracks, "predictions": preds or []}


def test_track_rows_suggestions_and_navigation() -> None:
    frames = []
    for i in range(12):
        walker = {"id": 1, "x": -1.0 + 0.25 * i, "y": 2.0, "vx": 1.0, "vy": 0.0, "status": "confirmed"}
        still = {"id": 2, "x": 1.0, "y": 1.0, "vx": 0.01, "vy": 0.0, "status": "confirmed"}
        tr = [walker, still] + ([{"id": 3, "x": 0.0, "y": 3.0, "vx": 1.0, "vy": 0.0, "status": "confirmed"}] if i < 2 else [])
        frames.append(_fr(i, tr))
    rows = tables.track_rows(frames, {2: "noise"})
    by = {r.id: r for r in rows}
    assert by[1].suggestion == "pedestrian" and by[1].n_points == 12
    assert by[1].path_m == pytest.approx(2.75) and by[1].mean_speed == pytest.approx(1.0)
    assert by[2].suggestion == "noise" and "stationary" in by[2].reason and by[2].label == "noise"
    assert by[3].suggestion == "noise" and "short-lived" in by[3].reason
    assert tables.next_unlabelled(rows, None) == 1
    assert tables.next_unlabelled(rows, 1) == 3
    assert tables.next_unlabelled(rows, 3) == 1
    counts = tables.label_counts(rows)
    assert counts == {"pedestrian": 0, "noise": 1, "unsure": 0, "unlabelled": 2, "total": 3}
    assert tables.noise_share(counts) == 1.0
    # one definition with the backend: noise / (pedestrian + noise); 1 / 2 / 1 labelled -> 2/3
    assert tables.noise_share({"pedestrian": 1, "noise": 2, "unsure": 1}) == pytest.approx(2 / 3)
    assert tables.noise_share({"unsure": 3}) is None
    assert "| 2 | noise |" in tables.track_table_md(rows)


def test_prediction_errors_against_the_track_one_second_later() -> None:
    frames = []
    for i in range(10):
        x = 0.25 * i
        frames.append(_fr(i, [{"id": 1, "x": x, "y": 1.0, "status": "confirmed"}], [{"track_id": 1, "x": x + 1.0 + 0.1, "y": 1.0}]))
    t, err = tables.prediction_errors(frames)
    assert t[0] == 0.0
    assert err[:6] == pytest.approx([0.1] * 6)
    assert np.isnan(err[6:]).all()  # no frame 1 s later
    _, none = tables.prediction_errors(frames, only_ids={2})
    assert np.isnan(none).all()


def test_metrics_markdown_lists_baselines() -> None:
    m = {
        "run_id": 3,
        "counts": {"tracks": 4, "pedestrian": 2, "noise": 1, "unsure": 0, "unlabelled": 1, "noise_id_share": 1 / 3},
        "prediction": {"online": {"rmse_m": 0.2, "hit_rate": 0.9, "n": 10}, "cv": {"rmse_m": 0.5, "hit_rate": 0.4, "n": 10}},
        "tracking": {"mota": 0.8},
    }
    md = tables.metrics_md(m)
    assert "| this run | 0.200 | 90.0 % | 10 |" in md and "| cv | 0.500 | 40.0 % | 10 |" in md
    assert "33.3 %" in md and "| mota | 0.800 |" in md
    cmp = tables.compare_md(m, {"tracking": {"mota": 0.9}}, "run 2", "run 3")
    assert "| tracking.mota | 0.800 | 0.900 |" in cmp and "run_id" not in cmp


def test_param_specs_cover_params_and_validate() -> None:
    specs = params_ui.param_specs()
    defaults = Params().model_dump(mode="json")
    keys = {s.key for s in specs}
    assert {"detect.pats.red_min", "detect.red.eps_m", "tracker.kind", "predictor.kind"} <= keys
    for s in specs:
        assert params_ui.get_path(defaults, s.path) == s.default
        if s.kind in ("int", "float"):
            assert s.lo is not None and s.hi is not None
            assert s.lo <= float(s.default) <= s.hi
    changed = params_ui.set_path(defaults, ("detect", "pats", "red_min"), params_ui.coerce(next(s for s in specs if s.key == "detect.pats.red_min"), 6.0))
    assert Params.model_validate(changed).detect.pats.red_min == 6
    assert defaults["detect"]["pats"]["red_min"] == 5  # set_path copies
    assert list(params_ui.groups(specs))[0] == "detect.preprocess"
