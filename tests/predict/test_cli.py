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
