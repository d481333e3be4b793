"""Sensor config, geometry and frame sources."""

from __future__ import annotations

import json
import warnings
import zipfile
from datetime import datetime
from pathlib import Path

import cv2
import numpy as np
import pytest
from pydantic import ValidationError

from pipeline.config import Params, SensorConfig
from pipeline.frames import (
    ArraySource,
    FolderSource,
    FrameConversionWarning,
    FrameDecodeError,
    FrameError,
    FrameSizeError,
    ZipSource,
    decode_png,
    encode_png,
    open_session,
    parse_sensor_timestamp,
    sensor_name,
)
from pipeline.geometry import m_to_px, m_to_px_index, px_to_m, range_azimuth_grid
from tests.conftest import real_frame_paths


def test_sensor_defaults_match_table_one(sensor: SensorConfig) -> None:
    assert (sensor.width, sensor.height) == (600, 350)
    assert sensor.pixel_size == 0.01
    assert sensor.frame_interval == 0.25
    assert sensor.n_range_bins == 93
    assert sensor.azimuth_steps == 150


def test_sensor_profile_json_and_yaml(tmp_path: Path) -> None:
    cfg = SensorConfig(fov_x=(-2.0, 2.0), fov_y=(0.5, 3.0))
    (tmp_path / "s.json").write_text(cfg.model_dump_json())
    assert SensorConfig.load(tmp_path / "s.json") == cfg
    (tmp_path / "s.yaml").write_text("pixel_size: 0.02\nfov_x: [-3.0, 3.0]\n")
    assert SensorConfig.load(tmp_path / "s.yaml").width == 300
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(ValueError, match="bad.json"):
        SensorConfig.load(tmp_path / "bad.json")


def test_sensor_rejects_inverted_fov() -> None:
    with pytest.raises(ValidationError, match="fov_x"):
        SensorConfig(fov_x=(3.0, -3.0))


def test_pixel_centre_mapping_is_exact(sensor: SensorConfig) -> None:
    x, y = px_to_m(0, 0, sensor)
    assert x == pytest.approx(-2.995) and y == pytest.approx(0.105)
    x, y = px_to_m(349, 599, sensor)
    assert x == pytest.approx(2.995) and y == pytest.approx(3.595)
    rows, cols = m_to_px(x, y, sensor)
    assert rows == pytest.approx(349) and cols == pytest.approx(599)
    r, c = m_to_px_index(0.0, 1.0, sensor)
    assert (int(r), int(c)) in {(89, 299), (90, 300), (89, 300), (90, 299)}
    rr, th = range_azimuth_grid(sensor)
    assert rr.shape == (350, 600)
    assert th[0, 0] < 0 < th[0, -1]


def test_params_round_trip_and_forbid_extra() -> None:
    p = Params()
    assert Params.model_validate_json(p.model_dump_json()) == p
    with pytest.raises(ValidationError, match="bogus"):
        Params.model_validate({"detect": {"bogus": 1}})
    with pytest.raises(ValidationError, match="blur_sigma_px"):
        Params.model_validate({"detect": {"preprocess": {"blur_sigma_px": -1}}})


def test_sensor_name_round_trip() -> None:
    ts = datetime(2025, 6, 1, 12, 30, 5, 250000)
    name = sensor_name(ts)
    assert name == "[2025-06-01 12-30-05-250].png"
    assert parse_sensor_timestamp(name) == ts
    assert parse_sensor_timestamp("frame_001.png") is None


def _write(path: Path, img: np.ndarray) -> None:
    assert cv2.imwrite(str(path), img)


def test_folder_source_uses_sensor_timestamps(tmp_path: Path, sensor: SensorConfig) -> None:
    img = np.zeros((350, 600), np.uint8)
    for ms in (0, 260, 500, 1010):  # irregular real spacing
        ts = datetime(2025, 6, 1, 12, 0, 0, ms * 1000) if ms < 1000 else datetime(2025, 6, 1, 12, 0, 1, 10000)
        _write(tmp_path / sensor_name(ts), img)
    src = FolderSource(tmp_path, sensor)
    assert [f.t for f in src] == pytest.approx([0.0, 0.26, 0.5, 1.01])


def test_folder_source_other_names_natural_order(tmp_path: Path, sensor: SensorConfig) -> None:
    for i in (1, 2, 10):
        img = np.full((350, 600), i, np.uint8)
        _write(tmp_path / f"f{i}.png", img)
    frames = FolderSource(tmp_path, sensor).frames()
    assert [f.name for f in frames] == ["f1.png", "f2.png", "f10.png"]
    assert [f.t for f in frames] == pytest.approx([0.0, 0.25, 0.5])
    assert [int(f.image[0, 0]) for f in frames] == [1, 2, 10]


def test_a_stray_name_among_sensor_frames_is_an_error_not_a_lost_gap(tmp_path: Path, sensor: SensorConfig) -> None:
    """Frames at 0, 0.25 and 5.0 s plus one other PNG: spacing all of them at 0.25 s would hide
    the 4.75 s dropout, so the folder is refused with the odd file named."""
    img = np.zeros((350, 600), np.uint8)
    for sec, ms in ((0, 0), (0, 250), (5, 0)):
        _write(tmp_path / sensor_name(datetime(2025, 6, 1, 12, 0, sec, ms * 1000)), img)
    _write(tmp_path / "notes.png", img)
    with pytest.raises(FrameError, match=r"1 of 4 frame names are not the sensor's .*: notes.png; remove or rename"):
        FolderSource(tmp_path, sensor)
    (tmp_path / "notes.png").unlink()
    assert [f.t for f in FolderSource(tmp_path, sensor)] == pytest.approx([0.0, 0.25, 5.0])
    from pipeline.frames import frame_times

    names = [sensor_name(datetime(2025, 6, 1, 12, 0, 0)), "a.png"]
    assert frame_times(names, sensor, strict=False)[0] == sorted(names, key=str.lower)


def test_zip_with_two_members_of_one_name_is_refused(tmp_path: Path, sensor: SensorConfig) -> None:
    z = tmp_path / "s.zip"
    with zipfile.ZipFile(z, "w") as zf:
        zf.writestr("a/f0.png", encode_png(np.zeros((350, 600), np.uint8)))
        zf.writestr("b/f0.png", encode_png(np.ones((350, 600), np.uint8)))
    with pytest.raises(FrameError, match=r"s.zip: two frames named f0.png \(a/f0.png and b/f0.png\)"):
        open_session(z)


def test_zip_source(tmp_path: Path, sensor: SensorConfig) -> None:
    z = tmp_path / "s.zip"
    with zipfile.ZipFile(z, "w") as zf:
        for i in range(3):
            zf.writestr(f"frames/f{i}.png", encode_png(np.full((350, 600), i, np.uint8)))
    src = open_session(z)
    assert isinstance(src, ZipSource) and len(src) == 3
    assert [int(f.image[5, 5]) for f in src] == [0, 1, 2]


def test_conversions_warn(sensor: SensorConfig) -> None:
    rgb = np.zeros((350, 600, 3), np.uint8)
    rgb[..., 1] = 200
    with pytest.warns(FrameConversionWarning, match="RGB"):
        g = decode_png(cv2.imencode(".png", rgb)[1].tobytes(), "rgb.png", sensor)
    assert g.dtype == np.uint8 and g.shape == (350, 600) and 100 < g[0, 0] < 200
    deep = np.full((350, 600), 65535, np.uint16)
    with pytest.warns(FrameConversionWarning, match="16-bit"):
        g16 = decode_png(cv2.imencode(".png", deep)[1].tobytes(), "deep.png", sensor)
    assert g16[0, 0] == 255
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        decode_png(encode_png(np.zeros((350, 600), np.uint8)), "ok.png", sensor)


def test_bad_frames_name_the_file(sensor: SensorConfig) -> None:
    with pytest.raises(FrameSizeError, match=r"small\.png.*100 x 50.*600 x 350"):
        decode_png(encode_png(np.zeros((50, 100), np.uint8)), "small.png", sensor)
    with pytest.raises(FrameDecodeError, match=r"empty\.png.*0 bytes"):
        decode_png(b"", "empty.png", sensor)
    with pytest.raises(FrameDecodeError, match=r"text\.png.*not a PNG"):
        decode_png(b"hello world", "text.png", sensor)
    data = encode_png(np.random.default_rng(0).integers(0, 255, (350, 600), dtype=np.uint8))
    with pytest.raises(FrameDecodeError, match=r"cut\.png"):
        decode_png(data[: len(data) // 2], "cut.png", sensor)
    with pytest.raises(FrameDecodeError, match="pixel limit"):
        decode_png(data, "big.png", None, max_pixels=1000)


def test_array_source_checks_size(sensor: SensorConfig) -> None:
    with pytest.raises(FrameSizeError, match="expected 600 x 350"):
        ArraySource([np.zeros((10, 10), np.uint8)], sensor)
    src = ArraySource([np.zeros((350, 600), np.uint8)] * 2, sensor, times=[0.0, 0.3])
    assert [f.t for f in src] == [0.0, 0.3]


def test_session_json_sensor(tmp_path: Path) -> None:
    (tmp_path / "frames").mkdir()
    cfg = SensorConfig(fov_x=(-1.0, 1.0))
    (tmp_path / "session.json").write_text(json.dumps({"sensor": cfg.model_dump(mode="json")}))
    _write(tmp_path / "frames" / "a.png", np.zeros((350, 200), np.uint8))
    src = open_session(tmp_path)
    assert src.sensor.width == 200 and len(src) == 1


def test_real_frames_decode(sensor: SensorConfig) -> None:
    for path in real_frame_paths():
        img = decode_png(path.read_bytes(), str(path), sensor)
        assert img.shape == (350, 600)
        nz = float((img > 0).mean())
        assert 0.03 < nz < 0.2, (path.name, nz)
