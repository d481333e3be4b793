"""``evaluate-tracking`` reads its two CSVs strictly: a bad cell is named by file, line and column."""

from __future__ import annotations

from pathlib import Path

import pytest

from pipeline.cli import main

GT = "frame,t,id,x,y,vx,vy,visible\n0,0.0,1,0.5,1.0,0,0,1\n1,0.25,1,0.6,1.0,0.4,0,1\n"
TRACKS = "t,frame,id,x,y\n0.0,0,7,0.52,1.0\n0.25,1,7,0.61,1.0\n"


def _run(tmp_path: Path, tracks: str, gt: str, capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    tp, gp = tmp_path / "tracks.csv", tmp_path / "ground_truth.csv"
    tp.write_text(tracks)
    gp.write_text(gt)
    rc = main(["evaluate-tracking", "--tracks", str(tp), "--gt", str(gp), "--json"])
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_good_files_score_a_perfect_track(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, _ = _run(tmp_path, TRACKS, GT, capsys)
    assert rc == 0 and '"mota": 1.0' in out and '"idf1": 1.0' in out


def test_tracks_without_frame_numbers_are_matched_by_time(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rc, out, _ = _run(tmp_path, TRACKS.replace("0.25,1,7", "0.25,,7"), GT, capsys)
    assert rc == 0 and '"mota": 1.0' in out


@pytest.mark.parametrize(
    ("tracks", "gt", "needle"),
    [
        (TRACKS, GT.replace("0.6,1.0,0.4", "nan,1.0,0.4"), "ground_truth.csv: line 3: column 'x': 'nan' is not a finite number"),
        (TRACKS, GT.replace("1,0.25,1,0.6", "1.5,0.25,1,0.6"), "ground_truth.csv: line 3: column 'frame': '1.5' is not an integer"),
        (TRACKS, GT.replace(",0,1\n1,", ",0,2\n1,"), "ground_truth.csv: line 2: column 'visible' must be 0 or 1"),
        (TRACKS.replace("0.61,1.0", "0.61,"), GT, "tracks.csv: line 3: column 'y': '' is not a finite number"),
        (TRACKS.replace("0.52,1.0", "abc,1.0"), GT, "tracks.csv: line 2: column 'x': 'abc' is not a finite number"),
        (TRACKS.replace(",7,0.52", ",,0.52"), GT, "tracks.csv: line 2: column 'id' is empty"),
        ("", GT, "tracks.csv: empty file"),
    ],
)
def test_bad_cells_are_named(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], tracks: str, gt: str, needle: str
) -> None:
    rc, out, err = _run(tmp_path, tracks, gt, capsys)
    assert rc == 2 and out == "" and needle in err, err


def test_a_missing_file_is_named(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    tp = tmp_path / "tracks.csv"
    tp.write_text(TRACKS)
    rc = main(["evaluate-tracking", "--tracks", str(tp), "--gt", str(tmp_path / "nope.csv")])
    assert rc == 2
    assert f"{tmp_path / 'nope.csv'}: cannot read (No such file or directory)" in capsys.readouterr().err
