"""Dataset builder: labels exactly the rows with a target 1 s later, none across gaps."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipeline.predict.dataset import (
    TrackDataError,
    build_sequences,
    label_tracks_from_ground_truth,
    read_tracks_csv,
    self_targets,
    table_from_arrays,
)


def _gap_table():  # type: ignore[no-untyped-def]
    # id 1: rows at 0..2.0 s every 0.25 s, then a gap (2.0 -> 3.0), then 3.0..4.5 s
    t1 = np.r_[np.arange(0, 2.01, 0.25), np.arange(3.0, 4.51, 0.25)]
    # id 2: 6 rows 0..1.25 s
    t2 = np.arange(0, 1.26, 0.25)
    t = np.r_[t1, t2]
    ids = [1] * len(t1) + [2] * len(t2)
    x = np.r_[t1, 10 + t2]
    return table_from_arrays(t, ids, x, np.zeros_like(x)), t1, t2


def test_self_targets_only_rows_with_a_row_1s_later_without_gap() -> None:
    table, t1, t2 = _gap_table()
    tg = self_targets(table, 1.0)
    lab = ~np.isnan(tg[:, 0])
    got = {(table.ids[k], round(float(table.t[k]), 2)) for k in np.flatnonzero(lab)}
    want = {("1", round(v, 2)) for v in np.arange(0, 1.01, 0.25)}  # 0..1.0 -> 1.0..2.0
    want |= {("1", round(v, 2)) for v in np.arange(3.0, 3.51, 0.25)}  # 3.0..3.5 -> 4.0..4.5
    want |= {("2", 0.0), ("2", 0.25)}
    assert got == want
    # the target is the same track's position 1 s later (x = t for id 1)
    for k in np.flatnonzero(lab):
        off = 10.0 if table.ids[k] == "2" else 0.0
        assert tg[k, 0] == pytest.approx(table.t[k] + 1.0 + off)
    # 1.25..2.0 s would need 2.25..3.0 s across the gap: unlabelled
    assert not any(lab[(table.code == 0) & (table.t > 1.1) & (table.t < 2.9)])


def test_sequences_split_at_gaps_with_masks() -> None:
    table, t1, _ = _gap_table()
    seqs = build_sequences(table, label="self")
    assert [(s.track_id, len(s)) for s in seqs] == [("1", 9), ("1", 7), ("2", 6)]
    s = seqs[0]
    assert s.mask_1s.tolist() == [True] * 5 + [False] * 4
    assert s.mask_025s.tolist() == [True] * 8 + [False]
    # no velocity columns: backward difference inside the sequence, 0 on its first row
    np.testing.assert_allclose(s.features[1:, 2], 1.0)
    assert s.features[0, 2] == 0.0 and seqs[1].features[0, 2] == 0.0


def test_target_columns_are_used_when_present(tmp_path: Path) -> None:
    p = tmp_path / "d.csv"
    p.write_text(
        "t,id,x,y,vx,vy,x_025s,y_025s,x_1s,y_1s\n"
        "0.0,7,0,0,1,0,0.25,0,1.0,0\n"
        "0.25,7,0.25,0,1,0,,,,\n"
    )
    seqs = build_sequences(read_tracks_csv(p))
    assert seqs[0].mask_1s.tolist() == [True, False]
    np.testing.assert_allclose(seqs[0].target_1s[0], [1.0, 0.0])


def test_label_tracks_from_ground_truth(tmp_path: Path) -> None:
    gt = tmp_path / "gt.csv"
    rows = ["frame,t,id,x,y,vx,vy,visible"]
    for f in range(12):
        t = 0.25 * f
        rows.append(f"{f},{t},1,{t:.3f},1.0,1,0,1")  # walker A along y = 1
        rows.append(f"{f},{t},2,0.0,3.0,0,0,{1 if f < 6 else 0}")  # B, invisible from frame 6
    gt.write_text("\n".join(rows) + "\n")
    tr = tmp_path / "tracks.csv"
    tr.write_text(
        "t,frame,id,x,y,vx,vy,v,status,x_pred_1s,y_pred_1s\n"
        "0.0,0,5,0.1,1.1,0,0,0,confirmed,,\n"  # near A -> A's position at 1.0 s
        "0.25,1,5,0.3,1.0,0,0,0,coasting,,\n"  # coasting: dropped
        "2.5,10,5,2.5,1.0,0,0,0,confirmed,,\n"  # A has no row at 3.5 s: unlabelled
        "0.5,2,6,0.2,2.9,0,0,0,confirmed,,\n"  # near B (visible) -> B at 1.5 s
        "1.5,6,6,0.0,3.0,0,0,0,confirmed,,\n"  # B invisible at frame 6: no match
        "0.5,2,7,-2.0,2.0,0,0,0,confirmed,,\n"  # clutter, nothing within 0.5 m
    )
    out = label_tracks_from_ground_truth(tr, gt, tmp_path / "lab.csv", id_prefix="s1-")
    assert out[0] == ["t", "id", "x", "y", "vx", "vy", "x_025s", "y_025s", "x_1s", "y_1s"]
    body = out[1:]
    assert [r[1] for r in body] == ["s1-5", "s1-5", "s1-6", "s1-6", "s1-7"]
    assert body[0][8:] == ["1.0000", "1.0000"] and body[0][6:8] == ["0.2500", "1.0000"]
    assert body[1][8:] == ["", ""]
    assert body[2][8:] == ["0.0000", "3.0000"]
    assert body[3][6:] == ["", "", "", ""] and body[4][6:] == ["", "", "", ""]
    assert read_tracks_csv(tmp_path / "lab.csv").targets["x_1s"][0] == 1.0


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("t,id,x\n0,1,0\n", "missing column(s) y"),
        ("t,id,x,y\n0,1,0,0\n0.25,1,nan,0\n", "line 3: column 'x'"),
        ("t,id,x,y\n0,1,0,0\n0.25,1,abc,0\n", "line 3: column 'x': 'abc' is not a number"),
        ("t,id,x,y\n0,1,0,0\n0.25,1,,0\n", "line 3: column 'x' is empty"),
        ("t,id,x,y\n0.5,1,0,0\n0.25,1,0,0\n", "line 3: column 't': time 0.25 s of id 1 is not after"),
        ("t,id,x,y\n0.5,1,0,0\n0.5,1,0,0\n", "line 3: column 't'"),
        ("t,id,x,y,vx\n0,1,0,0,1\n", "only one of the columns vx, vy"),
        ("", "empty file"),
    ],
)
def test_bad_csv_gives_clear_error(tmp_path: Path, text: str, needle: str) -> None:
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(TrackDataError) as exc:
        read_tracks_csv(p)
    assert str(p) in str(exc.value) and needle in str(exc.value)


def test_time_order_is_per_id(tmp_path: Path) -> None:
    p = tmp_path / "ok.csv"
    p.write_text("t,id,x,y\n1.0,1,0,0\n0.0,2,0,0\n1.25,1,0,0\n0.25,2,0,0\n")
    table = read_tracks_csv(p)
    assert table.ids == ("1", "1", "2", "2") and table.row.tolist() == [0, 2, 1, 3]


def test_label_tracks_same_id_only_drops_switches_and_ends(tmp_path: Path) -> None:
    gt = tmp_path / "gt.csv"
    rows = ["frame,t,id,x,y,vx,vy,visible"]
    for f in range(12):
        t = 0.25 * f
        rows.append(f"{f},{t},1,{t:.3f},1.0,1,0,1")  # A along y = 1
        rows.append(f"{f},{t},2,{t:.3f},2.0,1,0,1")  # B along y = 2
    gt.write_text("\n".join(rows) + "\n")
    tr = tmp_path / "tracks.csv"
    lines = ["t,frame,id,x,y,vx,vy,v,status,x_pred_1s,y_pred_1s"]
    for f in range(8):  # track 5 follows A for frames 0-3, then jumps to B
        t = 0.25 * f
        lines.append(f"{t},{f},5,{t:.3f},{1.0 if f < 4 else 2.0},1,0,1,confirmed,,")
    tr.write_text("\n".join(lines) + "\n")
    every = label_tracks_from_ground_truth(tr, gt)
    same = label_tracks_from_ground_truth(tr, gt, same_id_only=True)
    assert [r[8] != "" for r in every[1:]] == [True] * 8
    # frame 0's row 1 s later (frame 4) is on B: switch -> no label; frames 4-7 end within 1 s
    assert [r[8] != "" for r in same[1:]] == [False] * 8
    # the same track staying on A: labelled where its row 1 s later exists (frames 0-3)
    tr.write_text("\n".join(lines[:1] + [ln.replace(",2.0,1,0,1,", ",1.0,1,0,1,") for ln in lines[1:]]) + "\n")
    same = label_tracks_from_ground_truth(tr, gt, same_id_only=True)
    assert [r[8] != "" for r in same[1:]] == [True] * 4 + [False] * 4
    assert same[1][8:] == every[1][8:]


def test_diagnose_splits_and_reference_forecasts(tmp_path: Path) -> None:
    from pipeline.predict.cv import ConstantVelocityPredictor
    from pipeline.predict.diagnose import diagnose

    gt = tmp_path / "gt.csv"
    rows = ["frame,t,id,x,y,vx,vy,visible"]
    for f in range(12):
        t = 0.25 * f
        rows.append(f"{f},{t},1,{t:.3f},1.0,1,0,1")  # A walks along y = 1 at 1 m/s
        rows.append(f"{f},{t},2,0.0,2.0,0,0,1")  # B stands at (0, 2)
    gt.write_text("\n".join(rows) + "\n")
    tr = tmp_path / "tracks.csv"
    lines = ["t,frame,id,x,y,vx,vy,v,status,x_pred_1s,y_pred_1s"]
    for f in range(8):
        t = 0.25 * f
        lines.append(f"{t},{f},5,{t:.3f},1.1,0.5,0,0.5,confirmed,,")  # A, 0.1 m off, half speed
        lines.append(f"{t},{f},6,0.0,2.0,0,0,0,confirmed,,")  # B exactly
    tr.write_text("\n".join(lines) + "\n")
    rep = diagnose([(tr, gt)], {"cv": ConstantVelocityPredictor()})
    assert rep["labelled"] == 16 and rep["splits"]["stationary"]["n"] == 8
    mv = rep["splits"]["moving"]
    np.testing.assert_allclose(mv["pos+true_disp"]["rmse_m"], 0.1, atol=1e-9)  # = position error
    np.testing.assert_allclose(mv["pos+true_v"]["rmse_m"], 0.1, atol=1e-9)
    np.testing.assert_allclose(mv["cv"]["rmse_m"], np.hypot(0.5, 0.1), atol=1e-9)
    assert rep["splits"]["same"]["n"] == 8 and rep["splits"]["ends"]["n"] == 8


def test_simulated_ceiling_classifies_every_row() -> None:
    from pipeline.predict.diagnose import simulated_ceiling

    rep = simulated_ceiling(minutes=3.0, seed=2)
    kinds = rep["by_kind"]
    assert sum(k["n"] for k in kinds.values()) == rep["cv"]["n"] > 300
    assert sum(k["cv_misses"] for k in kinds.values()) == rep["cv"]["n"] - rep["cv"]["hits"]
    assert kinds["paused"]["cv_misses"] == 0 and kinds["walk"]["cv_misses"] <= 1
    # hedging: d = 0 is the cv forecast itself; shortening by more than any 1 s walk (0.30 m
    # vs >= 0.5 m/s) loses hits on walking rows
    short = rep["shortened"]
    assert short[0]["d_m"] == 0.0 and short[0]["hit_rate"] == rep["cv"]["hit_rate"]
    assert short[0]["rmse_m"] == pytest.approx(rep["cv"]["rmse_m"], rel=1e-12)
    assert short[-1]["d_m"] == 0.3 and short[-1]["hit_rate"] < short[0]["hit_rate"]


def test_confirmed_rows_of_a_table_equal_a_confirmed_only_read(tmp_path: Path) -> None:
    """``TrackTable.confirmed()`` (one read for `predict`) keeps exactly the rows, order and
    codes that ``read_tracks_csv(..., confirmed_only=True)`` gives."""
    tr = tmp_path / "tracks.csv"
    tr.write_text(
        "t,frame,id,x,y,vx,vy,v,status,x_pred_1s,y_pred_1s\n"
        "0.0,0,5,0.1,1.1,0,0,0,confirmed,,\n"
        "0.0,0,9,2.0,2.0,0,0,0,coasting,,\n"
        "0.25,1,5,0.3,1.0,0,0,0,coasting,,\n"
        "0.25,1,9,2.1,2.0,0,0,0,confirmed,,\n"
        "0.5,2,5,0.5,1.0,0,0,0,confirmed,,\n"
    )
    full = read_tracks_csv(tr)
    once = full.confirmed()
    twice = read_tracks_csv(tr, confirmed_only=True)
    assert len(full) == 5 and len(once) == 3
    assert list(once.row) == list(twice.row) == [0, 4, 3]
    assert once.ids == twice.ids == ("5", "5", "9")
    assert list(once.code) == list(twice.code) and once.raw == twice.raw
    np.testing.assert_array_equal(once.t, twice.t)
    np.testing.assert_array_equal(once.x, twice.x)
    assert read_tracks_csv(tmp_path / "tracks.csv").where(np.zeros(5, dtype=bool)).ids == ()
