"""``python -m pipeline detect``: CSV, overlays, params files and errors."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from pipeline.cli import main
from pipeline.config import SensorConfig
from pipeline.frames import encode_png
from pipeline.geometry import pixel_grid_m
from tests.detect.dissertation import dissertation_detect


def _session(tmp: Path, sensor: SensorConfig, n: int = 6) -> Path:
    folder = tmp / "sess" / "frames"
    folder.mkdir(parents=True)
    x, y = pixel_grid_m(sensor)
    for i in range(n):
        img = np.zeros((sensor.height, sensor.width), dtype=np.uint8)
        img[(x + 2.0) ** 2 + (y - 2.5) ** 2 <= 0.25**2] = 220  # static reflector
        img[(x - (-0.5 + 0.4 * i)) ** 2 + (y - 1.8) ** 2 <= 0.15**2] = 200  # walker
        (folder / f"f{i}.png").write_bytes(encode_png(img))
    return folder.parent


def test_detect_writes_csv_and_overlays(tmp_path: Path, sensor: SensorConfig) -> None:
    sess = _session(tmp_path, sensor)
    params = tmp_path / "p.json"
    # the dissertation's detection (plain centroid, no range offset), warm-up 1 frame
    params.write_text(json.dumps({"detect": dissertation_detect({"pats": {"warmup_frames": 1}}).model_dump(mode="json")}))
    out = tmp_path / "out"
    assert main(["detect", str(sess), "--out", str(out), "--params", str(params), "--overlays"]) == 0
    with (out / "detections.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == ["frame", "t", "band", "x", "y", "n_points", "extent_m", "x0", "y0", "x1", "y1"]
    blue = [r for r in rows if r["band"] == "blue"]
    red = [r for r in rows if r["band"] == "red"]
    walker = [r for r in blue if abs(float(r["y"]) - 1.8) < 0.2]
    reflector_blue = [r for r in blue if abs(float(r["y"]) - 2.5) < 0.2]
    assert len(walker) + len(reflector_blue) == len(blue)
    assert [int(r["frame"]) for r in walker] == [1, 2, 3, 4, 5]  # frame 0 is warm-up
    # the static reflector is blue (scores 1..4) until it turns red on the 5th frame
    assert [int(r["frame"]) for r in reflector_blue] == [1, 2, 3]
    for r in walker:
        i = int(r["frame"])
        assert abs(float(r["x"]) - (-0.5 + 0.4 * i)) <= 0.01 and abs(float(r["y"]) - 1.8) <= 0.01
        assert float(r["t"]) == 0.25 * i
    assert red and all(abs(float(r["x"]) + 2.0) <= 0.01 for r in red)  # red from frame 4
    assert {int(r["frame"]) for r in red} == {4, 5}
    overlays = sorted((out / "overlays").glob("*.png"))
    assert len(overlays) == 6


def test_detect_params_file_with_only_detection_part(tmp_path: Path, sensor: SensorConfig) -> None:
    sess = _session(tmp_path, sensor, n=2)
    params = tmp_path / "p.json"
    params.write_text(json.dumps({"pats": {"warmup_frames": 0}}))
    out = tmp_path / "out"
    assert main(["detect", str(sess), "--out", str(out), "--params", str(params)]) == 0
    assert (out / "detections.csv").read_text().count("blue") == 4  # walker + reflector, twice


def test_detect_errors_exit_2(tmp_path: Path, sensor: SensorConfig, capsys) -> None:  # type: ignore[no-untyped-def]
    assert main(["detect", str(tmp_path / "nope"), "--out", str(tmp_path / "o")]) == 2
    assert "no such session" in capsys.readouterr().err
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "a.png").write_bytes(b"not a png")
    assert main(["detect", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "a.png" in capsys.readouterr().err
    sess = _session(tmp_path, sensor, n=1)
    params = tmp_path / "p.json"
    params.write_text(json.dumps({"pats": {"warmup_frames": -3}}))
    assert main(["detect", str(sess), "--out", str(tmp_path / "o"), "--params", str(params)]) == 2
    assert "warmup_frames" in capsys.readouterr().err


def test_bench_paths_agree_on_a_short_session() -> None:
    import argparse

    from pipeline.detect.bench import bench

    out = bench(argparse.Namespace(frames=3, seed=3, json=True, only=None))
    assert out["identical"] is True
    assert out["frames"] == 3 and out["reference_frames"] == 3
    assert {"fps", "reference_fps", "speedup", "stage_ms", "dense_speedup"} <= set(out)
    assert set(out["stage_ms"]) >= {"blur", "red_dbscan", "blue_dbscan"}
