"""The whole front-end step: known answers on hand-made frames, warm-up, calibration, purity."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from pipeline.config import Params, SensorConfig
from pipeline.detect.calibration import exclusion_from_noise_map, save_mask_png
from pipeline.detect.params import DetectParams
from pipeline.detect.step import Detector, detect_step, init_detect_state, noise_map
from pipeline.frames import Frame, FrameError, FrameSizeError, decode_png
from pipeline.geometry import pixel_grid_m
from tests.conftest import real_frame_paths
from tests.detect.dissertation import dissertation_detect

H, W = 350, 600


def _frame(img: np.ndarray, i: int = 0) -> Frame:
    return Frame(index=i, t=0.25 * i, image=img, name=f"f{i}")


def _disc_image(sensor: SensorConfig, cx: float, cy: float, r: float, value: int = 200) -> np.ndarray:
    x, y = pixel_grid_m(sensor)
    return np.where((x - cx) ** 2 + (y - cy) ** 2 <= r * r, value, 0).astype(np.uint8)


def _binary_params(**pats: object) -> DetectParams:
    """Blur off and near field off: the foreground is exactly the non-zero pixels."""
    return dissertation_detect(
        {"preprocess": {"blur_sigma_px": 0.0, "near_field_m": 0.0}, "pats": {"warmup_frames": 0, **pats}}
    )


def test_bright_disc_centroid_within_one_pixel(sensor: SensorConfig) -> None:
    params = dissertation_detect({"pats": {"warmup_frames": 0}})
    det = Detector(sensor, params)
    res = det.step(_frame(_disc_image(sensor, 0.5, 2.0, 0.15)))
    assert len(res.detections) == 1
    d = res.detections[0]
    assert abs(d.x - 0.5) <= 0.01 and abs(d.y - 2.0) <= 0.01
    assert d.band == "blue" and res.candidates[d.cluster_index].n_points == d.n_points
    # held still, the disc turns red on the 5th frame with the same centroid
    for i in range(1, 5):
        res = det.step(_frame(_disc_image(sensor, 0.5, 2.0, 0.15), i))
    assert len(res.red_clusters) == 1 and not res.detections
    red = res.red_clusters[0]
    assert abs(red.x - 0.5) <= 0.01 and abs(red.y - 2.0) <= 0.01
    assert red.extent_m >= 0.3 and len(res.occlusion_boxes) == 1


def test_near_field_is_zeroed_in_the_foreground(sensor: SensorConfig) -> None:
    img = np.zeros((H, W), dtype=np.uint8)
    img[0:60, 250:350] = 255  # splash in front of the sensor (y < 0.7 m)
    img[200:240, 50:90] = 255
    for mode in ("radial", "rows"):
        params = dissertation_detect({"preprocess": {"blur_sigma_px": 0.0, "near_field_mode": mode}})
        _, res = detect_step(init_detect_state(sensor, params), _frame(img), params, sensor)
        assert res.otsu_mask[0:60, 250:350].all()
        assert not res.foreground[0:60, 250:350].any()
        assert res.foreground[200:240, 50:90].all()
        assert res.scores[0:60].max() == 0


def test_scripted_pats_scores_hold_occlusion_and_cap(sensor: SensorConfig) -> None:
    params = _binary_params()
    sq = np.zeros((H, W), dtype=np.uint8)
    sq[100:140, 100:140] = 255  # 40 x 40 square left of the midline
    blob = np.zeros_like(sq)
    blob[158:168, 110:120] = 255  # in the square's occlusion box (rows 100..169, cols 70..139)
    state = init_detect_state(sensor, params)
    scores = []
    for i in range(6):
        state, res = detect_step(state, _frame(sq | blob, i), params, sensor)
        scores.append((int(res.scores[100, 100]), int(res.scores[163, 115])))
    # frames 1..4 count up; red from frame 5; the occlusion box of frame 5 masks frame 6
    assert scores == [(1, 1), (2, 2), (3, 3), (4, 4), (5, 5), (6, 4)]
    assert len(res.red_clusters) == 1 and res.red_clusters[0].n_points == 1600
    assert res.occlusion_boxes[0].col0 == 70 and res.occlusion_boxes[0].row1 == 169
    # frame 7: 70 % of the square is foreground -> hold: no pixel of it is decremented
    part = sq.copy()
    part[128:140] = 0
    state, res = detect_step(state, _frame(part, 6), params, sensor)
    assert (res.scores[100:128, 100:140] == 7).all() and (res.scores[128:140, 100:140] == 6).all()
    assert res.scores[163, 115] == 3
    # frame 8: 50 % -> no hold
    half = sq.copy()
    half[120:140] = 0
    state, res = detect_step(state, _frame(half, 7), params, sensor)
    assert (res.scores[100:120, 100:140] == 8).all()
    assert (res.scores[120:128, 100:140] == 6).all() and (res.scores[128:140, 100:140] == 5).all()
    # frame 9: a protected track at the square's centre caps everything within 0.5 m at 4
    centre = np.array([[res.red_clusters[0].x, res.red_clusters[0].y]])
    s9, res = detect_step(state, _frame(sq, 8), params, sensor, centre, 0.5)
    assert res.scores[100:140, 100:140].max() == 4 and not res.red_clusters
    # the candidate-only variant scores pixels inside occlusion boxes normally
    loose = _binary_params().model_copy(deep=True)
    loose.occlusion.mask_scores = False
    st = init_detect_state(sensor, loose)
    for i in range(6):
        st, res = detect_step(st, _frame(sq | blob, i), loose, sensor)
    assert res.scores[163, 115] == 6
    assert not res.candidate_mask[158:168, 110:120].any()  # still masked for candidates


def _moving_blob_frames(sensor: SensorConfig, n: int) -> list[Frame]:
    return [_frame(_disc_image(sensor, -2.0 + 0.5 * i, 2.0, 0.15), i) for i in range(n)]


def test_warmup_emits_nothing_and_records_removals(sensor: SensorConfig) -> None:
    det = Detector(sensor, dissertation_detect())
    results = [det.step(f) for f in _moving_blob_frames(sensor, 6)]
    for r in results[:4]:
        assert r.warming_up and not r.detections
        assert [(rm.stage, rm.reason) for rm in r.removed] == [("warmup", "warmup")]
    for i, r in enumerate(results[4:], start=4):
        assert not r.warming_up and len(r.detections) == 1
        assert r.detections[0].x == pytest.approx(-2.0 + 0.5 * i, abs=0.01)


def test_exclusion_polygon_and_png(sensor: SensorConfig, tmp_path: Path) -> None:
    frames = _moving_blob_frames(sensor, 1)
    poly = [[(-2.3, 1.7), (-1.7, 1.7), (-1.7, 2.3), (-2.3, 2.3)]]
    params = dissertation_detect({"pats": {"warmup_frames": 0}, "exclusion": {"polygons_m": poly}})
    _, res = detect_step(init_detect_state(sensor, params), frames[0], params, sensor)
    assert not res.detections and not res.candidate_mask.any() and res.blue_mask.any()
    excl = init_detect_state(sensor, params).geometry.exclusion
    assert excl is not None and excl[190, 100] and not excl[190, 140] and excl.sum() == 60 * 60
    mask = np.zeros((H, W), dtype=bool)
    mask[150:230, 60:140] = True
    path = tmp_path / "mask.png"
    save_mask_png(mask, path)
    params = dissertation_detect({"pats": {"warmup_frames": 0}, "exclusion": {"mask_path": str(path)}})
    _, res = detect_step(init_detect_state(sensor, params), frames[0], params, sensor)
    assert not res.detections
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), np.zeros((10, 10), np.uint8))
    bad = dissertation_detect({"exclusion": {"mask_path": str(small)}})
    with pytest.raises(FrameSizeError, match="small.png"):
        init_detect_state(sensor, bad)
    with pytest.raises(FrameError, match="missing.png"):
        init_detect_state(sensor, dissertation_detect({"exclusion": {"mask_path": str(tmp_path / "missing.png")}}))


def test_noise_map_on_a_scripted_sequence(sensor: SensorConfig) -> None:
    params = _binary_params()
    det = Detector(sensor, params)
    assert det.noise_map().max() == 0.0
    for i in range(4):
        img = np.zeros((H, W), dtype=np.uint8)
        img[200:210, 200:210] = 255  # always
        if i < 1:
            img[300:310, 400:410] = 255  # one frame in four
        det.step(_frame(img, i))
    nm = det.noise_map()
    assert nm.dtype == np.float64 and nm.shape == (H, W)
    assert (nm[200:210, 200:210] == 1.0).all() and (nm[300:310, 400:410] == 0.25).all()
    assert nm.sum() == pytest.approx(100 * 1.0 + 100 * 0.25)
    assert np.array_equal(noise_map(det.state), nm)
    ex = exclusion_from_noise_map(nm, 0.5)
    assert ex.sum() == 100 and ex[205, 205]
    assert exclusion_from_noise_map(nm, 0.2, grow_px=2).sum() > 200
    with pytest.raises(ValueError, match="threshold"):
        exclusion_from_noise_map(nm, 1.5)


@pytest.mark.parametrize("live", [False, True], ids=["defaults", "liveness"])
def test_pure_step_and_wrapper_agree_and_state_is_not_mutated(sensor: SensorConfig, live: bool) -> None:
    from pipeline.detect.bench import synthetic_session

    frames = synthetic_session(10, sensor, np.random.default_rng(5))
    params = dissertation_detect(
        {"liveness": {"enabled": True, "red_detections": True, "red_min_level": 1.0}} if live else {}
    )
    det = Detector(sensor, params)
    state = init_detect_state(sensor, params)
    prot = np.array([[0.0, 2.0]])
    for f in frames:
        before = state.scores.copy(), state.fg_counts.copy()
        new_state, res = detect_step(state, f, params, sensor, prot, 0.5)
        assert np.array_equal(state.scores, before[0]) and np.array_equal(state.fg_counts, before[1])
        wres = det.step(f, prot, 0.5)
        assert res.detections == wres.detections
        assert np.array_equal(res.scores, wres.scores)
        # the result shares its score and blur arrays with the next state: both read-only
        assert not res.scores.flags.writeable and not res.blurred.flags.writeable
        assert res.scores is new_state.scores
        assert [c.box_px for c in res.red_clusters] == [c.box_px for c in wres.red_clusters]
        if live and f.index >= params.pats.warmup_frames:
            assert res.detections and all(d.liveness is not None for d in res.detections)
        state = new_state
    assert state.frame_count == det.state.frame_count == 10
    assert (state.prev_blurred is not None) == live


def test_bad_frame_size_names_the_frame(sensor: SensorConfig) -> None:
    params = dissertation_detect()
    with pytest.raises(FrameSizeError, match="tiny.*10 x 5 px, expected 600 x 350"):
        detect_step(init_detect_state(sensor, params), Frame(0, 0.0, np.zeros((5, 10), np.uint8), "tiny"), params, sensor)


def test_params_round_trip_and_validation() -> None:
    p = dissertation_detect({"occlusion": {"straddle": "bbox"}, "red": {"algorithm": "sklearn"}})
    assert DetectParams.model_validate_json(p.model_dump_json()) == p
    root = Params.model_validate({"detect": json.loads(p.model_dump_json())})
    assert root.detect == p
    with pytest.raises(ValueError, match="blur_sigma_px"):
        dissertation_detect({"preprocess": {"blur_sigma_px": -1}})
    with pytest.raises(ValueError, match="straddle"):
        dissertation_detect({"occlusion": {"straddle": "up"}})


def test_real_frames_run_through_every_stage(sensor: SensorConfig) -> None:
    paths = real_frame_paths()
    assert len(paths) == 3
    params = dissertation_detect({"pats": {"warmup_frames": 0, "red_min": 2}})
    det = Detector(sensor, params)
    for i, p in enumerate(paths * 2):
        img = decode_png(p.read_bytes(), str(p), sensor)
        res = det.step(Frame(i, 0.25 * i, img, p.name))
        assert res.blurred.shape == res.otsu_mask.shape == res.candidate_mask.shape == (H, W)
        assert res.otsu_mask.dtype == bool and res.scores.dtype == np.uint8
        assert 0 < res.otsu_threshold < 255 and res.otsu_mask.any()
        assert not (res.candidate_mask & res.red_mask).any()
        assert not res.foreground[0, 300]  # near field
        assert set(res.timings_ms) == {
            "blur", "otsu", "pats", "red_dbscan", "occlusion", "boundary", "blue_dbscan", "consolidate"
        }
        for c in res.candidates:
            assert res.candidate_mask[c.rows, c.cols].all()
    assert res.red_clusters and res.occlusion_boxes  # red from the 2nd frame (red_min 2)
    assert det.noise_map().max() > 0
