"""sigma_m reaches the outputs: the predict CSV's sigma_pred_1s and FrameResult predictions."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from pipeline.cli import main
from pipeline.predict.api import make_predictor, spread_table
from pipeline.predict.dataset import read_tracks_csv
from pipeline.predict.params import PredictorParams
from pipeline.predict.step import init_predict_state, predict_step
from pipeline.track.types import Track


def test_predict_csv_has_the_spread(tmp_path: Path) -> None:
    src = tmp_path / "tracks.csv"
    rows = ["t,id,x,y"] + [f"{0.25 * k:.2f},1,{0.2 * k:.3f},1.0" for k in range(12)]
    src.write_text("\n".join(rows) + "\n")
    out = tmp_path / "o.csv"
    assert main(["predict", str(src), "--out", str(out)]) == 0
    got = list(csv.DictReader(out.open()))
    sig = np.array([float(r["sigma_pred_1s"]) for r in got])
    want = spread_table(make_predictor(PredictorParams()), read_tracks_csv(src))  # type: ignore[arg-type]
    assert want is not None and np.allclose(sig, want, atol=1e-4)
    assert sig[0] > sig[-1] > 0  # wide at the track start, narrower with history
    assert main(["predict", str(src), "--out", str(out), "--model", "kalman"]) == 0
    assert "sigma_pred_1s" not in next(csv.DictReader(out.open()))  # kalman has no spread


def test_predict_step_carries_sigma_m() -> None:
    pr = make_predictor(PredictorParams())
    st = init_predict_state()
    pred = {}
    for k in range(6):
        tr = Track(id=7, t=0.25 * k, x=0.2 * k, y=1.0, vx=0.8, vy=0.0, status="confirmed", hits=k + 1, misses=0)
        st, pred = predict_step(st, (tr,), pr)
    sig = pred[7].sigma_m
    assert sig is not None and 0.0 < sig < 1.0
    _, p2 = predict_step(init_predict_state(), (tr,), make_predictor(PredictorParams(kind="cv")))
    assert p2[7].sigma_m is None
