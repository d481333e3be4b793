"""Sessions: determinism, files and ground truth columns, scene JSON round trip and errors."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from pipeline.cli import main
from pipeline.frames import open_session, parse_sensor_timestamp
from pipeline.sim.scenes import Scene, SceneError, load_scene, scene_names
from pipeline.sim.session import GT_COLUMNS, simulate_session


def _frames(d: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted((d / "frames").glob("*.png"))}


def test_same_seed_gives_byte_identical_frames(tmp_path: Path) -> None:
    sc = load_scene("lab")
    simulate_session(sc, 1.0, 5, tmp_path / "a")
    simulate_session(sc, 1.0, 5, tmp_path / "b")
    simulate_session(sc, 1.0, 6, tmp_path / "c")
    a, b, c = _frames(tmp_path / "a"), _frames(tmp_path / "b"), _frames(tmp_path / "c")
    assert len(a) == 4 and a == b
    assert list(a.values()) != list(c.values())
    assert (tmp_path / "a" / "ground_truth.csv").read_bytes() == (tmp_path / "b" / "ground_truth.csv").read_bytes()


def test_session_files_ground_truth_and_label_masks(tmp_path: Path) -> None:
    out = tmp_path / "s"
    rc = main(["simulate-session", "--scene", "crowd", "--seconds", "1.5", "--seed", "3", "--out", str(out), "--label-masks"])
    assert rc == 0
    names = sorted(p.name for p in (out / "frames").glob("*.png"))
    assert len(names) == 6
    stamps = [parse_sensor_timestamp(n) for n in names]
    assert all(s is not None for s in stamps)
    gaps = np.diff([s.timestamp() for s in stamps if s is not None])
    assert np.all(np.abs(gaps - 0.25) <= 0.0041)  # 250 ms +- 2 ms jitter on each frame
    meta = json.loads((out / "session.json").read_text())
    for key in ("sensor", "scene", "seed", "simulator_version"):
        assert key in meta
    assert meta["seed"] == 3 and meta["scene"]["name"] == "crowd"
    src = open_session(out)
    assert len(src) == 6
    with (out / "ground_truth.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert tuple(rows[0].keys()) == GT_COLUMNS
    assert {r["visible"] for r in rows} <= {"0", "1"}
    assert len({r["id"] for r in rows}) >= 5  # 5-8 people at once in the crowd
    lab = cv2.imread(str(out / "labels" / names[3]), cv2.IMREAD_UNCHANGED)
    img = cv2.imread(str(out / "frames" / names[3]), cv2.IMREAD_UNCHANGED)
    assert lab.shape == img.shape
    assert np.all((lab > 0) == (img > 0))  # every lit pixel has a label, every dark one none
    codes = set(np.unique(lab).tolist())
    assert codes & {11, 12, 13, 14, 15}
    frame3 = [r for r in rows if r["frame"] == "3"]
    for r in frame3:
        n_px = int(np.count_nonzero(lab == 10 + int(r["id"])))
        assert (r["visible"] == "1") == (n_px >= 25)


def test_scene_json_round_trip_and_bundled_scenes_load(tmp_path: Path) -> None:
    assert {"lab", "corridor", "crowd", "stop_and_go"} <= set(scene_names())
    for name in scene_names():
        sc = load_scene(name)
        p = tmp_path / f"{name}.json"
        p.write_text(sc.model_dump_json(indent=2))
        again = load_scene(p)
        assert again == sc
        assert Scene.model_validate_json(sc.model_dump_json()) == sc


def test_bad_scene_json_names_the_field(tmp_path: Path) -> None:
    data = json.loads(load_scene("lab").model_dump_json())
    data["boxes"][0]["specular"] = -1.0
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(data))
    with pytest.raises(SceneError, match=r"boxes\.0\.specular"):
        load_scene(p)
    data = json.loads(load_scene("lab").model_dump_json())
    data["flow"]["places"][1]["sped"] = 1.0
    p.write_text(json.dumps(data))
    with pytest.raises(SceneError, match=r"flow\.places\.1\.sped"):
        load_scene(p)
    with pytest.raises(SceneError, match="unknown scene"):
        load_scene("no_such_scene")
    rc = main(["simulate-session", "--scene", str(p), "--seconds", "1", "--out", str(tmp_path / "x")])
    assert rc == 2
