"""The evaluation table and the default rule (`pipeline.predict.benchmark`)."""

from __future__ import annotations

from pipeline.predict.benchmark import choose_default, evaluate_all, markdown
from pipeline.predict.params import PredictorParams


def _cell(r: float) -> dict[str, float]:
    return {"rmse_m": r, "hit_rate": 0.5, "n": 10}


def test_default_rule() -> None:
    rows = {
        "real: clean": {"kalman": _cell(0.30), "a": _cell(0.20), "b": _cell(0.25)},
        "real: noise": {"kalman": _cell(0.40), "a": _cell(0.30), "b": _cell(0.39)},
        "pipeline tracks": {"kalman": _cell(0.90), "a": _cell(0.95), "b": _cell(0.80)},
    }
    # a has the lowest real mean but is worse than kalman on one row: b wins
    assert choose_default(rows) == "b"
    rows["pipeline tracks"]["b"] = _cell(0.91)
    assert choose_default(rows) == "kalman"  # nobody beats kalman everywhere
    assert choose_default({"x": {"a": _cell(1.0)}}) is None


def test_evaluate_all_smoke_and_the_shipped_default_follows_the_rule() -> None:
    ev = evaluate_all(("imm", "kalman", "stay"), sim_minutes=2.0)
    assert len([k for k in ev["rows"] if k.startswith("real")]) == 5
    assert all(v["imm"]["n"] > 1000 for k, v in ev["rows"].items() if k.startswith("real"))
    assert ev["default"] == PredictorParams().kind == "imm"
    md = markdown(ev)
    assert md.count("\n") == len(ev["rows"]) + 2 and "| `imm` |" in md
