"""Sensor config, geometry and frame sources."""

from __future__ import annotations

import json
import warnings
import zipfile
from datetime import datetime, timedelta
from pathlib import Path

import cv2
import numpy as np
import pytest
from pydantic import ValidationError

from pipeline.config import Params, SensorConfig
from pipeline.frames import (
    PNG_SIGNATURE,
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
    to_gray_u8,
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


# --------------------------------------------------------------- review defects (fix-cli)


def _png_chunk(kind: bytes, data: bytes) -> bytes:
    import struct
    import zlib

    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def _raw_png(rows: np.ndarray, colour_type: int, palette: bytes | None = None) -> bytes:
    """An 8-bit PNG of ``rows`` (H, W * bytes per pixel) with the given IHDR colour type."""
    import struct
    import zlib

    h, w = rows.shape[0], {3: rows.shape[1], 4: rows.shape[1] // 2}[colour_type]
    raw = b"".join(b"\x00" + r.tobytes() for r in rows.astype(np.uint8))
    out = PNG_SIGNATURE + _png_chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, colour_type, 0, 0, 0))
    if palette is not None:
        out += _png_chunk(b"PLTE", palette)
    return out + _png_chunk(b"IDAT", zlib.compress(raw)) + _png_chunk(b"IEND", b"")


def _stamp(sec: float) -> str:
    return sensor_name(datetime(2025, 8, 12, 14, 3, 22) + timedelta(seconds=sec))


def _zip_frames(path: Path, n: int = 3, compression: int = zipfile.ZIP_STORED) -> list[bytes]:
    datas = [encode_png(np.full((350, 600), 40 * i + 1, np.uint8)) for i in range(n)]
    with zipfile.ZipFile(path, "w", compression=compression) as zf:
        for i, d in enumerate(datas):
            zf.writestr(f"f{i}.png", d)
    return datas


@pytest.mark.parametrize("compression", [zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED])
def test_a_damaged_zip_member_is_named_not_a_traceback(
    tmp_path: Path, sensor: SensorConfig, capsys: pytest.CaptureFixture[str], compression: int
) -> None:
    z = tmp_path / "crc.zip"
    _zip_frames(z, 3, compression)
    info = zipfile.ZipFile(z).getinfo("f1.png")
    b = bytearray(z.read_bytes())
    b[info.header_offset + 30 + len("f1.png") + info.compress_size // 2] ^= 0xFF  # f1's data
    z.write_bytes(bytes(b))
    src = open_session(z)
    it = iter(src)
    assert next(it).name == "f0.png"
    with pytest.raises(FrameDecodeError, match=r"crc\.zip:f1\.png: damaged zip member, cannot extract it \("):
        next(it)
    from pipeline.cli import main

    assert main(["detect", str(z), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert f"error: {z}:f1.png: damaged zip member" in err and "Traceback" not in err


def test_an_encrypted_zip_is_refused_when_opened(tmp_path: Path, sensor: SensorConfig) -> None:
    z = tmp_path / "enc.zip"
    _zip_frames(z, 2)
    b = bytearray(z.read_bytes())
    for sig, off in ((b"PK\x03\x04", 6), (b"PK\x01\x02", 8)):  # set the "encrypted" flag bit
        i = b.find(sig)
        while i >= 0:
            b[i + off] |= 0x1
            i = b.find(sig, i + 4)
    z.write_bytes(bytes(b))
    with pytest.raises(FrameError, match=r"enc\.zip:f0\.png: member is encrypted \(2 of 2 frames are\); password"):
        open_session(z)


def test_macos_metadata_in_zips_and_folders_is_skipped(tmp_path: Path, sensor: SensorConfig) -> None:
    z = tmp_path / "mac.zip"
    junk = b"\x00\x05\x16\x07\x00\x02\x00\x00Mac OS X        "  # an AppleDouble header
    with zipfile.ZipFile(z, "w") as zf:
        for i in range(2):
            zf.writestr(f"rec/{_stamp(0.25 * i)}", encode_png(np.full((350, 600), i + 1, np.uint8)))
            zf.writestr(f"__MACOSX/rec/._{_stamp(0.25 * i)}", junk)
        zf.writestr("rec/._stray.png", junk)
    src = open_session(z)
    assert [int(f.image[0, 0]) for f in src] == [1, 2] and src.times == [0.0, 0.25]
    (tmp_path / "d").mkdir()
    _write(tmp_path / "d" / _stamp(0), np.zeros((350, 600), np.uint8))
    (tmp_path / "d" / f"._{_stamp(0)}").write_bytes(junk)
    assert len(open_session(tmp_path / "d")) == 1


def test_a_sensor_style_name_with_an_impossible_date_is_named(tmp_path: Path, sensor: SensorConfig) -> None:
    img = np.zeros((350, 600), np.uint8)
    _write(tmp_path / _stamp(0), img)
    _write(tmp_path / "[2025-13-45 14-03-24-000].png", img)
    with pytest.raises(
        FrameError,
        match=rf"^{tmp_path}: 1 frame name\(s\) look like the sensor's '\[YYYY-MM-DD HH-MM-SS-mmm\]\.png' "
        r"but hold an invalid date or time: \[2025-13-45 14-03-24-000\]\.png \(month must be in 1\.\.12\)",
    ):
        open_session(tmp_path)
    from pipeline.frames import frame_times

    assert frame_times(["[2025-13-45 14-03-24-000].png"], sensor, strict=False)[1] == [0.0]


def test_two_frames_with_one_timestamp_are_refused_naming_both(tmp_path: Path, sensor: SensorConfig) -> None:
    img = np.zeros((350, 600), np.uint8)
    for i in range(3):
        _write(tmp_path / _stamp(0.25 * i), img)
    twin = tmp_path / _stamp(0.25)
    twin.with_suffix(".PNG").write_bytes(twin.read_bytes())
    with pytest.raises(
        FrameError,
        match=r"duplicate frame timestamp 2025-08-12 14:03:22\.250: \[2025-08-12 14-03-22-250\]\.PNG and "
        r"\[2025-08-12 14-03-22-250\]\.png; each frame needs its own time",
    ):
        open_session(tmp_path)


@pytest.mark.parametrize(
    ("content", "needle"),
    [
        (b"{bad", "session.json: not valid JSON: Expecting property name"),
        (b'{"sensor": {"pixel_sz": 0.01}}', "session.json: invalid parameters: sensor.pixel_sz: Extra inputs are not permitted"),
        (b'{"sensor": {"frame_rate_hz": -4}}', "session.json: invalid parameters: sensor.frame_rate_hz: Input should be greater than 0"),
        (b'{"sensor": [1, 2]}', "session.json: sensor: expected a mapping of sensor settings, got list"),
        (b"\xff\xfe{}", "session.json: not UTF-8 text (byte 0xff at offset 0)"),
    ],
)
def test_session_json_errors_name_the_file_and_field(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], content: bytes, needle: str
) -> None:
    (tmp_path / "frames").mkdir()
    _write(tmp_path / "frames" / "a.png", np.zeros((350, 600), np.uint8))
    (tmp_path / "session.json").write_bytes(content)
    from pipeline.cli import main

    assert main(["track", str(tmp_path), "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {tmp_path}/{needle}") and len(err.splitlines()) == 1
    with pytest.raises(ValueError, match="session.json: "):
        open_session(tmp_path)


def test_conversion_notes_one_line_per_kind(sensor: SensorConfig) -> None:
    import io

    from pipeline.frames import conversion_notes

    ramp = (np.arange(600) % 256).astype(np.uint8)[None, :].repeat(350, axis=0)
    grey_palette = bytes(v for i in range(256) for v in (i, i, i))
    palette_png = _raw_png(ramp, 3, grey_palette)
    ga = np.stack([ramp, np.full_like(ramp, 255)], axis=2).reshape(350, 1200)
    gray_alpha_png = _raw_png(ga, 4)
    rgb_png = cv2.imencode(".png", np.dstack([ramp] * 3))[1].tobytes()
    out = io.StringIO()
    with conversion_notes(out):
        for i in range(3):
            assert (decode_png(rgb_png, f"rgb{i}.png", sensor) == ramp).all()
        assert (decode_png(palette_png, "pal.png", sensor) == ramp).all()
        assert (decode_png(gray_alpha_png, "ga.png", sensor) == ramp).all()
        assert (to_gray_u8(np.dstack([ramp] * 3), "array[0]") == ramp).all()
        decode_png(encode_png(ramp), "plain.png", sensor)
    assert out.getvalue().splitlines() == [
        "note: 3 frames were RGB, converted to grayscale (first: rgb0.png)",
        "note: 1 frame was palette, converted to grayscale (pal.png)",
        "note: 1 frame was gray+alpha, converted to grayscale (ga.png)",
        "note: 1 frame was colour (3-channel), converted to grayscale (array[0])",
    ]


def test_cli_prints_one_conversion_note_not_a_warning_per_frame(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from pipeline.cli import main

    for i in range(4):
        _write(tmp_path / _stamp(0.25 * i), np.zeros((350, 600, 3), np.uint8))
    assert main(["track", str(tmp_path), "--out", str(tmp_path / "o"), "--no-progress", "--predictor", "none"]) == 0
    notes = [ln for ln in capsys.readouterr().err.splitlines() if "RGB" in ln]
    assert notes == [f"note: 4 frames were RGB, converted to grayscale (first: {tmp_path / _stamp(0)})"]
