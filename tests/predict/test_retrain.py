"""retrain_default: the recipe is valid `train` options, the default is chosen by the rule."""

from __future__ import annotations

import argparse
from pathlib import Path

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
    assert a.loss != "mse" and a.mirror and a.lr_patience > 2 and a.patience > 5
    h = ap.parse_args([*base, *SOFTHIT_RECIPE])
    assert h.loss == "softhit" and h.mse_weight > 0
    m = ap.parse_args([*base, *MSE_RECIPE])
    assert predict_cli.init_loss(m.init, m.loss, m.mse_weight) == ("mse", 0.0) and m.mixture == 0


def test_a_report_of_the_same_inputs_is_reused_and_another_is_not(tmp_path: Path) -> None:
    import json

    from pipeline.predict.retrain_default import input_digests, reusable_evaluations

    models = [("a", tmp_path / "a.pt"), ("b", tmp_path / "b.pt")]
    data = [tmp_path / "val.csv"]
    for p in [m for _, m in models] + data:
        p.write_text(p.name)
    report = tmp_path / "report.json"
    block = {"a": {"pipeline_val": {}}, "b": {"pipeline_val": {}}}
    files = [m for _, m in models] + data
    report.write_text(json.dumps({"models": block, "inputs": input_digests(files)}))
    assert reusable_evaluations(report, models, data) == block
    # rewriting a file with the same bytes (as every run does with the datasets) is fine
    data[0].write_text("val.csv")
    assert reusable_evaluations(report, models, data) == block
    # a retrained model, a remade dataset, another set of models, no report: evaluate again
    models[1][1].write_text("retrained")
    assert reusable_evaluations(report, models, data) is None
    models[1][1].write_text("b.pt")
    data[0].write_text("other rows")
    assert reusable_evaluations(report, models, data) is None
    data[0].write_text("val.csv")
    assert reusable_evaluations(report, models[:1], data) is None
    report.write_text(json.dumps({"models": block}))  # a report of an older version
    assert reusable_evaluations(report, models, data) is None
    assert reusable_evaluations(tmp_path / "missing.json", models, data) is None
