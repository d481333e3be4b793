"""Recorded motion: UCY cuts into the view, trajectory CSVs (errors name file, row, column) and
sessions rendered from them."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from pipeline.cli import main
from pipeline.sim.realmotion import (
    Track,
    TrajectoryFileError,
    clip_to_fov,
    cut_window,
    load_ucy,
    read_trajectories,
    resample,
    write_trajectories,
)
from pipeline.sim.scenes import load_scene


def _ucy(path: Path) -> Path:
    # person 7 walks +x at 1 m/s through (10, 5) from t = 0 to 8 s (frames every 0.4 s);
    # person 9 stands at (10, 6) from t = 2 to 4 s
    lines = [f"{10 * k:.1f}\t7.0\t{6.0 + 0.4 * k:.4f}\t5.0" for k in range(21)]
    lines += [f"{10 * k:.1f}\t9.0\t10.0\t6.0" for k in range(5, 11)]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_cut_rotates_shifts_and_resamples_into_the_view(tmp_path: Path) -> None:
    tracks = load_ucy(_ucy(tmp_path / "r.txt"))
    assert [t.id for t in tracks] == [7, 9] and tracks[0].t[1] == pytest.approx(0.4)
    # (10, 5) to the view centre (0, 1.85), rotated 90 deg: walking +x becomes walking +y
    cut = cut_window(tracks, 1.0, 6.0, (10.0, 5.0), rotate_deg=90.0)
    walker = next(c for c in cut if np.ptp(c.xy[:, 1]) > 1.0)
    assert np.allclose(np.diff(walker.t), 0.25) and walker.t[0] >= 0.0
    assert np.allclose(walker.xy[:, 0], 0.0, atol=1e-9)
    # at window time t the walker is at recording x = 6 + (t + 1), i.e. y = 1.85 + (t + 1 - 4)
    assert np.allclose(walker.xy[:, 1], 1.85 + walker.t - 3.0, atol=1e-9)
    assert walker.xy[:, 1].min() >= 0.1 and walker.xy[:, 1].max() <= 3.6
    stander = next(c for c in cut if np.ptp(c.xy[:, 1]) < 1e-9)
    # (10, 6) is 1 m left of the centre after the rotation
    assert np.allclose(stander.xy, [-1.0, 1.85]) and stander.t[0] == pytest.approx(1.0)
    assert sorted(c.id for c in cut) == [1, 2]
    mirrored = cut_window(tracks, 1.0, 6.0, (10.0, 5.0), rotate_deg=90.0, mirror=True)
    assert any(np.allclose(c.xy, [-1.0, 1.85]) for c in mirrored)  # x mirrored before the turn: still 1 m left
    w2 = next(c for c in mirrored if np.ptp(c.xy[:, 1]) > 1.0)
    assert np.all(np.diff(w2.xy[:, 1]) < 0)  # the walker now walks the other way


def test_leaving_and_coming_back_gives_a_new_person() -> None:
    t = np.arange(0.0, 10.0, 0.25)
    x = np.where(t < 5.0, -4.0 + t, 6.0 - t)  # out of view (x < -3) at the start and end
    tr = [Track(1, t, np.stack([x, np.full_like(t, 2.0)], axis=1))]
    pieces = clip_to_fov(resample(tr, 4.0))
    assert len(pieces) == 1  # enters at t = 1 s, turns at x = 1, leaves again at t = 9 s
    y_jump = [Track(1, t, np.stack([np.zeros_like(t), np.where((t > 3) & (t < 5), 5.0, 2.0)], axis=1))]
    assert len(clip_to_fov(resample(y_jump, 4.0))) == 2


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("", r"empty file"),
        ("t,id,x\n0,1,0\n", r"row 1: missing column\(s\) y"),
        ("t,id,x,y\n0,1,0.5,2\n0.25,1,abc,2\n", r"row 3, column 'x': 'abc' is not a number"),
        ("t,id,x,y\n0,1,0.5,2\n0,1,0.6,2\n", r"column 't': id 1 has two rows at t = 0 s"),
        ("t,id,x,y\n0,,0.5,2\n", r"row 2, column 'id': empty"),
        ("t,id,x,y\n", r"no data rows"),
    ],
)
def test_bad_trajectory_files_name_the_file_row_and_column(tmp_path: Path, text: str, match: str) -> None:
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(TrajectoryFileError, match=match) as exc:
        read_trajectories(p)
    assert str(p) in str(exc.value)


def test_session_from_a_trajectory_file_follows_it(tmp_path: Path) -> None:
    # A walks across at 2 Hz from t = 0 to 4 s; B appears at t = 1.5 s and stands; ids are
    # strings in the file and renumbered by first appearance
    rows = [(0.5 * k, "walker-a", -1.5 + 0.5 * k, 2.0) for k in range(9)]
    rows += [(1.5 + 0.5 * k, "b", 1.0, 3.0) for k in range(3)]
    p = tmp_path / "tr.csv"
    with p.open("w", newline="") as fh:
        wr = csv.writer(fh)
        wr.writerow(["t", "id", "x", "y"])
        wr.writerows(sorted(rows))
    out = tmp_path / "s"
    rc = main(["simulate-session", "--scene", "lab", "--trajectories", str(p), "--seconds", "3",
               "--seed", "1", "--jitter-ms", "0", "--out", str(out)])
    assert rc == 0
    assert len(list((out / "frames").glob("*.png"))) == 12
    with (out / "ground_truth.csv").open() as fh:
        gt = list(csv.DictReader(fh))
    a = [r for r in gt if r["id"] == "1"]
    b = [r for r in gt if r["id"] == "2"]
    assert len(a) == 12  # every frame 0..2.75 s
    for r in a:  # linear interpolation of the 2 Hz samples at the frame times
        assert float(r["x"]) == pytest.approx(-1.5 + float(r["t"]), abs=1e-3)
        assert float(r["y"]) == pytest.approx(2.0) and float(r["vx"]) == pytest.approx(1.0, abs=1e-3)
    assert [float(r["t"]) for r in b] == [1.5, 1.75, 2.0, 2.25, 2.5]  # from its first to its last row
    assert all(float(r["x"]) == pytest.approx(1.0) for r in b)
    assert any(r["visible"] == "1" for r in a)
    import json

    meta = json.loads((out / "session.json").read_text())
    assert meta["trajectories"] == "tr.csv" and meta["pedestrians"] == 2
    # a bad file is refused before anything is written
    bad = tmp_path / "bad.csv"
    bad.write_text("t,id,x,y\n0,1,zero,2\n")
    assert main(["simulate-session", "--scene", "lab", "--trajectories", str(bad), "--seconds", "1",
                 "--out", str(tmp_path / "t")]) == 2
    assert not (tmp_path / "t").exists()


def test_cut_trajectories_command_writes_a_replayable_file(tmp_path: Path) -> None:
    src = _ucy(tmp_path / "r.txt")
    out = tmp_path / "cut.csv"
    assert main(["cut-trajectories", str(src), "--start", "1", "--seconds", "6", "--centre", "10", "5",
                 "--rotate", "90", "--out", str(out)]) == 0
    tracks = read_trajectories(out)
    assert len(tracks) == 2 and all(np.allclose(np.diff(t.t), 0.25) for t in tracks)
    write_trajectories(tracks, tmp_path / "again.csv")
    assert (tmp_path / "again.csv").read_text() == out.read_text()
    # nobody in view: a clear error, exit code 2
    assert main(["cut-trajectories", str(src), "--centre", "100", "100", "--out", str(tmp_path / "x.csv")]) == 2


def test_the_replayed_scene_is_the_committed_cut() -> None:
    sc = load_scene("ucy_zara")
    path = sc.trajectories_path()
    assert path is not None and path.is_file()
    repo = Path(__file__).resolve().parents[2]
    recut = cut_window(load_ucy(repo / "datasets" / "ucy" / "crowds_zara03.txt"), 240.0, 60.0, (4.7, 6.9), 90.0)
    committed = read_trajectories(path)
    assert len(recut) == len(committed)
    for a, b in zip(recut, committed, strict=True):
        assert np.allclose(a.t, b.t, atol=1e-3) and np.allclose(a.xy, b.xy, atol=1e-4)
    n_at_once = np.bincount(np.concatenate([np.round(t.t * 4).astype(int) for t in committed]))
    assert 2.0 <= float(np.mean(n_at_once)) <= 4.0 and n_at_once.max() <= 6
