"""Named improvement params (position, consolidation, candidate foreground), profiles and the
detection-quality diagnostic: known answers on hand-made frames."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pipeline.config import ConfigFileError, Params, SensorConfig
from pipeline.detect.diagnose import QualityAccumulator, detect_quality
from pipeline.detect.params import DetectParams
from pipeline.detect.profiles import list_profiles, load_params_file, load_profile
from pipeline.detect.step import Detector, range_offset
from pipeline.frames import Frame, encode_png
from pipeline.geometry import pixel_grid_m
from tests.detect.dissertation import dissertation_detect


def _frame(img: np.ndarray, i: int = 0) -> Frame:
    return Frame(index=i, t=0.25 * i, image=img, name=f"f{i}")


def _binary(extra: dict[str, object]) -> DetectParams:
    base: dict[str, object] = {
        "preprocess": {"blur_sigma_px": 0.0, "near_field_m": 0.0},
        "pats": {"warmup_frames": 0},
    }
    base.update(extra)
    return dissertation_detect(base)


def test_range_offset_moves_along_the_range() -> None:
    assert range_offset(3.0, 4.0, 1.0) == pytest.approx((3.6, 4.8))
    assert range_offset(3.0, 4.0, 0.0) == (3.0, 4.0)
    assert range_offset(0.3, 0.4, -1.0) == pytest.approx((0.0, 0.0))  # never through the sensor


def test_intensity_and_foreground_centroids(sensor: SensorConfig) -> None:
    # a 30 x 20 px rectangle, left half 150, right half 250 (no blur: Otsu keeps both halves),
    # so the intensity centroid is col 300 + (150 * 7 + 250 * 22) / 400 = 316.375
    img = np.zeros((sensor.height, sensor.width), dtype=np.uint8)
    img[200:220, 300:315] = 150
    img[200:220, 315:330] = 250
    x_left = sensor.fov_x[0]
    for method, col in (("mean", 314.5), ("intensity", 316.375), ("foreground", 314.5)):
        det = Detector(sensor, _binary({"position": {"centroid": method}}))
        d = det.step(_frame(img)).detections
        assert len(d) == 1
        assert d[0].x == pytest.approx(x_left + (col + 0.5) * sensor.pixel_size, abs=1e-9)
        assert d[0].y == pytest.approx(sensor.fov_y[0] + 210.0 * sensor.pixel_size, abs=1e-9)


def test_range_offset_param_moves_the_detection(sensor: SensorConfig) -> None:
    x, y = pixel_grid_m(sensor)
    img = np.where((x - 0.0) ** 2 + (y - 2.0) ** 2 <= 0.15**2, 200, 0).astype(np.uint8)
    d0 = Detector(sensor, _binary({})).step(_frame(img)).detections[0]
    d1 = Detector(sensor, _binary({"position": {"range_offset_m": 0.1}})).step(_frame(img)).detections[0]
    assert np.hypot(d1.x, d1.y) - np.hypot(d0.x, d0.y) == pytest.approx(0.1, abs=1e-9)


def _two_blobs(sensor: SensorConfig) -> np.ndarray:
    # two rectangles 0.525 m apart (centroids), 600 px and 250 px
    img = np.zeros((sensor.height, sensor.width), dtype=np.uint8)
    img[190:210, 285:315] = 200  # centre (x, y) = (0.0, 2.1), 600 px
    img[195:205, 340:365] = 200  # centre (0.525, 2.1), 250 px
    return img


def test_consolidation_representative_largest_vs_weighted_mean(sensor: SensorConfig) -> None:
    img = _two_blobs(sensor)
    big = Detector(sensor, _binary({})).step(_frame(img))
    assert len(big.candidates) == 2 and len(big.detections) == 1
    d = big.detections[0]
    assert (d.x, d.y) == pytest.approx((0.0, 2.1), abs=1e-9) and d.n_points == 600
    assert [r.stage for r in big.removed] == ["consolidate"]
    wm = Detector(sensor, _binary({"consolidate": {"representative": "weighted_mean"}})).step(_frame(img))
    d = wm.detections[0]
    assert (d.x, d.y) == pytest.approx((250 * 0.525 / 850, 2.1), abs=1e-9)
    assert d.n_points == 850
    assert (d.box_m.x0, d.box_m.x1) == pytest.approx((-0.15, 0.65))
    small = Detector(sensor, _binary({"consolidate": {"radius_m": 0.4}})).step(_frame(img))
    assert len(small.detections) == 2


def test_require_foreground_drops_the_trail(sensor: SensorConfig) -> None:
    x, y = pixel_grid_m(sensor)

    def blob(cx: float) -> np.ndarray:
        return np.where((x - cx) ** 2 + (y - 2.0) ** 2 <= 0.15**2, 200, 0).astype(np.uint8)

    # the disc moves 0.2 m per frame: its previous pixels stay blue (s = 1) for a frame
    for flag, expect_x in ((False, None), (True, 0.4)):
        det = Detector(sensor, _binary({"boundary": {"require_foreground": flag}}))
        for i in range(3):
            res = det.step(_frame(blob(0.2 * i), i))
        trail = res.candidate_mask & ~res.foreground
        assert trail.any() != flag
        assert len(res.detections) == 1
        if expect_x is not None:
            assert res.detections[0].x == pytest.approx(expect_x, abs=0.01)
        else:
            assert res.detections[0].x < 0.4 - 0.05  # the trail drags the plain centroid back


def test_dissertation_preset_has_the_dissertations_detection() -> None:
    d = dissertation_detect()
    assert d.consolidate.radius_m == 1.0 and d.consolidate.representative == "largest"
    assert d.position.centroid == "mean" and d.position.range_offset_m == 0.0
    assert d.boundary.require_foreground is False


def test_profiles_load_and_name_the_choices(tmp_path: Path) -> None:
    assert "sim_tuned" in list_profiles()
    p = load_profile("sim_tuned")
    assert isinstance(p, Params)
    assert p.detect != dissertation_detect()
    assert p.tracker == Params().tracker  # the profile holds only the detection block
    with pytest.raises(ConfigFileError, match="sim_tuned"):
        load_profile("no_such_profile")
    only = tmp_path / "d.json"
    only.write_text(json.dumps({"consolidate": {"radius_m": 0.5}}))
    assert load_params_file(only).detect.consolidate.radius_m == 0.5


def test_quality_figures_on_a_scripted_session(tmp_path: Path, sensor: SensorConfig) -> None:
    # a disc walking at y = 2.0 m, 0.2 m per frame, with ground truth; a second GT pedestrian
    # that has no echo is missed (no foreground); a static blob far away stays a false
    # detection until it turns red
    x, y = pixel_grid_m(sensor)
    folder = tmp_path / "s" / "frames"
    folder.mkdir(parents=True)
    rows = ["frame,t,id,x,y,vx,vy,visible"]
    for i in range(8):
        cx = -1.0 + 0.2 * i
        img = np.where((x - cx) ** 2 + (y - 2.0) ** 2 <= 0.15**2, 200, 0).astype(np.uint8)
        (folder / f"f{i:02d}.png").write_bytes(encode_png(img))
        rows.append(f"{i},{0.25 * i:.3f},1,{cx:.4f},2.0000,0.8,0,1")
        rows.append(f"{i},{0.25 * i:.3f},2,1.5000,3.0000,0,0,1")
        rows.append(f"{i},{0.25 * i:.3f},3,9.0000,3.0000,0,0,1")  # outside the image: ignored
    (tmp_path / "s" / "ground_truth.csv").write_text("\n".join(rows) + "\n")
    params = Params(detect=_binary({"boundary": {"require_foreground": True}}))
    q = detect_quality(tmp_path / "s", params, with_tracker=False)
    assert q["frames"] == 8 and q["visible_gt"] == 16
    assert q["recall_0.3"] == 0.5 and q["recall_0.5"] == 0.5
    assert q["fp_per_frame"] == 0.0 and q["multi_share"] == 0.0
    assert q["centroid_rmse_m"] < 0.01 and q["jump_rmse_m"] < 0.01
    assert q["missed_because"] == {"no_foreground": 8}
    acc = QualityAccumulator()
    assert acc.summary()["frames"] == 0


def test_protect_min_radius_widens_small_tracker_discs(sensor: SensorConfig) -> None:
    # a static disc r = 0.3 m held for 6 frames, protected at its centre with a 0.1 m disc:
    # outside 0.1 m it turns red (s >= 5); with protect_min_radius_m 0.5 it all stays blue
    x, y = pixel_grid_m(sensor)
    img = np.where((x - 0.0) ** 2 + (y - 2.0) ** 2 <= 0.3**2, 200, 0).astype(np.uint8)
    centre = np.array([[0.0, 2.0]])
    for min_r, red_expected in ((0.0, True), (0.5, False)):
        det = Detector(sensor, _binary({"pats": {"warmup_frames": 0, "protect_min_radius_m": min_r}}))
        for i in range(6):
            res = det.step(_frame(img, i), centre, 0.1)
        assert bool(res.red_mask.any()) == red_expected
        assert res.scores.max() == (6 if red_expected else 4)


def test_detect_quality_cli(tmp_path: Path, sensor: SensorConfig, capsys: pytest.CaptureFixture[str]) -> None:
    from pipeline.cli import main

    x, y = pixel_grid_m(sensor)
    folder = tmp_path / "s" / "frames"
    folder.mkdir(parents=True)
    rows = ["frame,t,id,x,y,vx,vy,visible"]
    for i in range(6):
        cx = -1.0 + 0.2 * i
        img = np.where((x - cx) ** 2 + (y - 2.0) ** 2 <= 0.15**2, 200, 0).astype(np.uint8)
        (folder / f"f{i:02d}.png").write_bytes(encode_png(img))
        rows.append(f"{i},{0.25 * i:.3f},1,{cx:.4f},2.0000,0.8,0,1")
    (tmp_path / "s" / "ground_truth.csv").write_text("\n".join(rows) + "\n")
    assert main(["detect-quality", str(tmp_path / "s"), "--profile", "sim_tuned", "--json", "--no-track"]) == 0
    q = json.loads(capsys.readouterr().out)
    assert q["frames"] == 2 and q["visible_gt"] == 2  # 4 warm-up frames
    assert q["recall_0.3"] == 1.0
