"""retrain_default: the recipe is valid `train` options, the default is chosen by the rule."""

from __future__ import annotations

import argparse

from pipeline.predict import cli as predict_cli
from pipeline.predict.retrain_default import (
    MSE_RECIPE,
    PIPELINE_RECIPE,
    SOFTHIT_RECIPE,
    choose_default,
)


def _r(rmse: float, hit: float, kf_rmse: float = 1.0) -> dict[str, dict[str, float]]:
    return {"lstm": {"rmse_m": rmse, "hit_rate": hit}, "kalman": {"rmse_m": kf_rmse, "hit_rate": 0.3}}


def test_choose_default_highest_hit_among_rmse_eligible() -> None:
    # b has the most hits but its RMSE is only 5 % below kalman: not eligible
    val = {"a": _r(0.70, 0.30), "b": _r(0.95, 0.50), "c": _r(0.85, 0.41)}
    assert choose_default(val) == "c"
    assert choose_default({"a": _r(0.70, 0.30), "b": _r(0.95, 0.50)}) == "a"
    # none eligible: lowest RMSE
    assert choose_default({"a": _r(0.99, 0.30), "b": _r(0.95, 0.50)}) == "b"


def test_recipes_are_valid_train_options() -> None:
    ap = argparse.ArgumentParser()
    predict_cli.register(ap.add_subparsers())
    base = ["train", "--train", "a.csv", "--val", "b.csv", "--out", "m.pt"]
    a = ap.parse_args([*base, *PIPELINE_RECIPE])
    assert a.loss != "mse" and a.mirror
    h = ap.parse_args([*base, *SOFTHIT_RECIPE])
    assert h.loss == "softhit" and h.mse_weight > 0
    m = ap.parse_args([*base, *MSE_RECIPE])
    assert predict_cli.init_loss(m.init, m.loss, m.mse_weight) == ("mse", 0.0) and m.mixture == 0
