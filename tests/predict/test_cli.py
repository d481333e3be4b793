"""Prediction commands end to end through ``python -m pipeline`` (in-process)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from pipeline.cli import main
from tests.predict.synth import curved_table, write_csv


def _read(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.mark.parametrize("model", ["cv", "kalman", "lstm"])
def test_predict_adds_columns_to_every_row_in_file_order(tmp_path: Path, model: str) -> None:
    src = tmp_path / "tracks.csv"
    src.write_text(
        "t,id,x,y,status\n"
        "0.0,1,0.0,1.0,confirmed\n0.0,2,2.0,2.0,confirmed\n0.25,1,0.25,1.0,confirmed\n"
        "0.25,2,2.0,2.25,confirmed\n0.5,1,0.5,1.0,confirmed\n1.5,1,1.5,1.0,confirmed\n"
    )
    out = tmp_path / "pred.csv"
    assert main(["predict", str(src), "--out", str(out), "--model", model]) == 0
    rows = _read(out)
    assert [r["id"] for r in rows] == ["1", "2", "1", "2", "1", "1"]
    assert all(r["status"] == "confirmed" for r in rows)
    xs = np.array([[float(r["x_pred_1s"]), float(r["y_pred_1s"])] for r in rows])
    assert np.isfinite(xs).all()
    if model == "cv":
        np.testing.assert_allclose(xs[4], [1.5, 1.0])  # 1 m/s along x
        np.testing.assert_allclose(xs[5], [1.5, 1.0])  # after a 1 s gap: no difference, v = 0


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("t,id,y\n0,1,0\n", "missing column(s) x"),
        ("t,id,x,y\n0,1,0,0\n0.25,1,NaN,0\n", "line 3: column 'x'"),
        ("t,id,x,y\n1,1,0,0\n0.5,1,0,0\n", "line 3: column 't'"),
    ],
)
def test_predict_bad_input_exit_code_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, needle: str
) -> None:
    src = tmp_path / "bad.csv"
    src.write_text(text)
    assert main(["predict", str(src), "--out", str(tmp_path / "o.csv"), "--model", "cv"]) == 2
    err = capsys.readouterr().err
    assert str(src) in err and needle in err


@pytest.mark.parametrize("content", [b"t,id,x,y\n0,1,0,0\n", b"PK\x03\x04 but not a zip"])
def test_a_file_that_is_not_a_checkpoint_is_named_exit_code_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], content: bytes
) -> None:
    src = tmp_path / "tracks.csv"
    src.write_text("t,id,x,y\n0,1,0,0\n0.25,1,0.25,0\n")
    fake = tmp_path / "fake.pt"
    fake.write_bytes(content)
    assert main(["predict", str(src), "--out", str(tmp_path / "o.csv"), "--model", str(fake)]) == 2
    err = capsys.readouterr().err
    assert f"{fake}: not a" in err and "Traceback" not in err
    assert not (tmp_path / "o.csv").exists()


def test_train_then_evaluate_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rng = np.random.default_rng(3)
    write_csv(str(tmp_path / "tr.csv"), curved_table(rng, 8, 20, noise=0.02), with_targets=True)
    write_csv(str(tmp_path / "va.csv"), curved_table(rng, 4, 20, noise=0.02), with_targets=True)
    model = tmp_path / "m.pt"
    args = ["train", "--train", str(tmp_path / "tr.csv"), "--val", str(tmp_path / "va.csv")]
    assert main(args + ["--out", str(model), "--epochs", "2", "--no-progress", "--seed", "1"]) == 0
    capsys.readouterr()
    assert main(["evaluate-prediction", "--model", str(model), "--data", str(tmp_path / "va.csv"), "--json"]) == 0
    ev = json.loads(capsys.readouterr().out)
    assert set(ev["results"]) == {"lstm", "cv", "kalman"}
    n = ev["labelled_rows"]
    assert n == 4 * 16 and all(r["n"] == n for r in ev["results"].values())
    from pipeline.predict.lstm import load_checkpoint

    _, _, meta = load_checkpoint(model)
    assert meta["training"]["config"]["seed"] == 1 and meta["data"]["train"]["rows"] == 160
    assert meta["metrics"]["val"]["results"]["lstm"]["n"] == n
    cfg = meta["training"]["config"]
    assert cfg["patience"] == 5 and cfg["lr_patience"] == 2  # Table III's early stopping, defaults

    # the schedule options reach the training config, and bad ones are refused by name
    m2 = tmp_path / "m2.pt"
    assert main(args + ["--out", str(m2), "--epochs", "1", "--no-progress", "--patience", "9",
                        "--lr-patience", "4"]) == 0
    cfg2 = load_checkpoint(m2)[2]["training"]["config"]
    assert cfg2["patience"] == 9 and cfg2["lr_patience"] == 4
    capsys.readouterr()
    assert main(args + ["--out", str(tmp_path / "m3.pt"), "--patience", "0", "--no-progress"]) == 2
    assert "(--patience) = 0: expected >= 1" in capsys.readouterr().err and not (tmp_path / "m3.pt").exists()


# --------------------------------------------------------------- review defects (fix-cli)

COASTING_CSV = (  # tracks.csv columns without vx, vy (so cv differences the positions)
    "t,frame,id,x,y,status,x_pred_1s,y_pred_1s\n"
    "0.0,0,1,0.0,1.0,confirmed,,\n"
    "0.25,1,1,0.25,1.0,confirmed,,\n"
    "0.5,2,1,0.5,1.0,confirmed,,\n"
    "0.75,3,1,9.0,1.0,coasting,,\n"  # the tracker's guess, far off
    "1.0,4,1,1.0,1.0,confirmed,,\n"
)


def test_predict_skips_coasting_rows_like_track(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """cv forecasts x + v * 1 s with v the backward difference from the previous measured row;
    the coasting row at 0.75 s is neither history nor forecast, so the 1.0 s row starts a new
    sequence after a 0.5 s gap (> max_gap_s 0.375): v = 0 and the forecast is its own position
    (with the coasting row as history it was 1.0 - 32 m/s * 1 s = -31)."""
    src = tmp_path / "tracks.csv"
    src.write_text(COASTING_CSV)
    out = tmp_path / "pred.csv"
    assert main(["predict", str(src), "--out", str(out), "--model", "cv"]) == 0
    assert "5 rows, 1 not confirmed (no forecast), 4 forecasts by cv" in capsys.readouterr().err
    rows = _read(out)
    assert [r["status"] for r in rows] == ["confirmed"] * 3 + ["coasting", "confirmed"]
    assert [(r["x_pred_1s"], r["y_pred_1s"]) for r in rows] == [
        ("0.0000", "1.0000"), ("1.2500", "1.0000"), ("1.5000", "1.0000"), ("", ""), ("1.0000", "1.0000"),
    ]
    # --params: the predictor block sets kind and max_gap_s; 0.6 s joins the 0.5 s step, so
    # v = (1.0 - 0.5) m / 0.5 s = 1 m/s and the forecast is 2.0
    p = tmp_path / "p.json"
    p.write_text(json.dumps({"predictor": {"kind": "cv", "max_gap_s": 0.6}}))
    assert main(["predict", str(src), "--out", str(out), "--params", str(p)]) == 0
    assert _read(out)[4]["x_pred_1s"] == "2.0000"
    capsys.readouterr()
    p.write_text(json.dumps({"predictor": {"kind": "lstm", "model_path": "no_such_site.pt"}}))
    assert main(["predict", str(src), "--out", str(out), "--params", str(p)]) == 2
    assert capsys.readouterr().err.startswith(f"error: {p}: predictor.model_path: file 'no_such_site.pt' not found")


@pytest.mark.parametrize(("model", "tol_m"), [("lstm", 0.003), ("kalman", 0.001)])
def test_predict_on_track_output_reproduces_tracks_forecasts(tmp_path: Path, model: str, tol_m: float) -> None:
    """The remaining difference is the 0.1 mm rounding of x, y, vx, vy in tracks.csv (the same
    rows from unrounded values agree to < 1e-6 m), amplified by the LSTM to at most ~2 mm.
    In these 160 frames track 2 is hidden (frames 60-61) and re-acquired: kalman restarts there
    online, and so does predict (without the restart it was 1.5 m off)."""
    lab = Path(__file__).resolve().parents[2] / "sample_sessions" / "lab"
    out = tmp_path / "run"
    assert main(["track", str(lab), "--out", str(out), "--limit", "160", "--no-progress", "--predictor", model]) == 0
    assert json.loads((out / "summary.json").read_text())["predictor"] == model
    assert main(["predict", str(out / "tracks.csv"), "--out", str(tmp_path / "pred.csv"), "--model", model]) == 0
    a, b = _read(out / "tracks.csv"), _read(tmp_path / "pred.csv")
    assert [(r["t"], r["id"], r["status"]) for r in a] == [(r["t"], r["id"], r["status"]) for r in b]
    assert any(r["status"] == "coasting" for r in a)
    assert [r["x_pred_1s"] == "" for r in a] == [r["x_pred_1s"] == "" for r in b]
    d = [
        np.hypot(float(ra["x_pred_1s"]) - float(rb["x_pred_1s"]), float(ra["y_pred_1s"]) - float(rb["y_pred_1s"]))
        for ra, rb in zip(a, b, strict=True)
        if ra["x_pred_1s"]
    ]
    assert len(d) > 50 and max(d) < tol_m


def test_predict_restarts_a_history_where_track_stopped_reporting_the_id(tmp_path: Path) -> None:
    """Frames 4-5 have no row of id 1 (hidden by the tracker): online its history is dropped,
    so at frame 6 the kalman filter starts afresh (velocity 0: forecast = position). Without
    the restart the filter carried on at ~1 m/s across the 1 s gap (< reset_gap_s 2 s)."""
    src = tmp_path / "tracks.csv"
    src.write_text(
        "t,frame,id,x,y,status\n0.0,0,1,0.0,1.0,confirmed\n0.25,1,1,0.25,1.0,confirmed\n"
        "0.5,2,1,0.5,1.0,confirmed\n0.75,3,1,0.75,1.0,coasting\n1.5,6,1,1.5,1.0,confirmed\n"
        "0.0,0,2,0.0,2.0,confirmed\n"
    )
    out = tmp_path / "pred.csv"
    assert main(["predict", str(src), "--out", str(out), "--model", "kalman"]) == 0
    rows = _read(out)
    assert (rows[4]["x_pred_1s"], rows[4]["y_pred_1s"]) == ("1.5000", "1.0000")
    assert float(rows[2]["x_pred_1s"]) > 1.0 and rows[3]["x_pred_1s"] == ""
    assert (rows[5]["id"], rows[5]["x_pred_1s"]) == ("2", "0.0000")


def test_model_none_is_refused_alike_and_rows_are_named_by_predictor(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rng = np.random.default_rng(3)
    data = tmp_path / "va.csv"
    write_csv(str(data), curved_table(rng, 4, 20, noise=0.02), with_targets=True)
    msg = "error: --model none: this command needs a predictor; expected one of imm, lstm, lstm_dissertation, cv, kalman, stay or the path of a model checkpoint (.pt)\n"
    assert main(["predict", str(data), "--out", str(tmp_path / "o.csv"), "--model", "none"]) == 2
    assert capsys.readouterr().err == msg
    assert main(["evaluate-prediction", "--model", "none", "--data", str(data)]) == 2
    assert capsys.readouterr().err == msg
    assert main(["evaluate-prediction", "--model", "kalman", "--data", str(data), "--json"]) == 0
    ev = json.loads(capsys.readouterr().out)
    assert set(ev["results"]) == {"kalman", "cv"}
    assert main(["evaluate-prediction", "--model", "cv", "--data", str(data)]) == 0
    table = capsys.readouterr().out.splitlines()
    assert [ln.split()[0] for ln in table[3:]] == ["cv", "kalman"] and "lstm" not in "".join(table)


def test_no_labelled_rows_is_refused_for_validation_and_evaluation(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rng = np.random.default_rng(3)
    write_csv(str(tmp_path / "tr.csv"), curved_table(rng, 4, 20, noise=0.02), with_targets=True)
    unl = tmp_path / "unl.csv"
    unl.write_text("t,id,x,y,x_1s,y_1s\n0,1,0,0,,\n0.25,1,0.25,0,,\n")
    model = tmp_path / "m.pt"
    argv = ["train", "--train", str(tmp_path / "tr.csv"), "--val", str(unl), "--out", str(model), "--no-progress"]
    assert main(argv) == 2
    assert capsys.readouterr().err.startswith(f"error: {unl}: validation data has no labelled rows")
    assert not model.exists()
    assert main(["evaluate-prediction", "--model", "cv", "--data", str(unl)]) == 2
    out = capsys.readouterr()
    assert out.err.startswith(f"error: {unl}: no labelled rows") and "nan" not in out.out


def test_mixture_without_mdn_is_refused_before_reading_data(capsys: pytest.CaptureFixture[str]) -> None:
    for extra in (["--mixture", "3"], ["--loss", "mdn"], ["--mixture", "3", "--loss", "mse"]):
        assert main(["train", "--train", "missing.csv", "--val", "missing.csv", "--out", "m.pt", *extra]) == 2
        assert capsys.readouterr().err == "error: --mixture needs --loss mdn (and --loss mdn needs --mixture K)\n"


@pytest.mark.parametrize("radius", ["0", "-1", "nan"])
def test_label_tracks_refuses_a_radius_that_is_not_positive(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], radius: str
) -> None:
    src = tmp_path / "tracks.csv"
    src.write_text(COASTING_CSV)
    gt = tmp_path / "gt.csv"
    gt.write_text("frame,t,id,x,y,vx,vy,visible\n0,0.0,1,0.0,1.0,0,0,1\n")
    out = tmp_path / "lab.csv"
    assert main(["label-tracks", str(src), "--ground-truth", str(gt), "--out", str(out), "--radius", radius]) == 2
    assert capsys.readouterr().err.startswith(f"error: radius must be positive, got {float(radius)}")
    assert not out.exists()
