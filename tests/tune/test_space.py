"""The search space read from the params models' tune_space annotations."""

from __future__ import annotations

import pytest
from pydantic import Field, ValidationError

from pipeline.config import Params
from pipeline.paramsbase import ParamsModel
from pipeline.tune.space import apply_values, search_space, tune_space


def test_every_range_end_is_a_valid_value_of_its_field() -> None:
    for kind in ("kalman", "nearest"):
        base = Params.model_validate({"tracker": {"kind": kind}})
        dims = search_space(base)
        assert dims, kind
        for d in dims:
            for v in (d.low, d.high):
                p = apply_values(base, {d.path: v})  # raises if a bound is outside the field's own
                node = p
                for part in d.path.split("."):
                    node = getattr(node, part)
                assert node == pytest.approx(v)


def test_only_the_active_tracker_kind_is_searched() -> None:
    kalman = {d.path for d in search_space(Params.model_validate({"tracker": {"kind": "kalman"}}))}
    nearest = {d.path for d in search_space(Params.model_validate({"tracker": {"kind": "nearest"}}))}
    assert "tracker.kalman.gate_chi2" in kalman and not any(p.startswith("tracker.nearest") for p in kalman)
    assert "tracker.nearest.gate_m" in nearest and not any(p.startswith("tracker.kalman") for p in nearest)
    # red and blue clusters share a class: two independent dimensions
    assert {"detect.red.eps_m", "detect.blue.eps_m"} <= kalman
    assert {p.split(".")[0] for p in kalman} == {"detect", "tracker"}


class _Part(ParamsModel):
    enabled: bool = False
    gain: float = Field(default=1.0, ge=0.0, le=5.0, json_schema_extra=tune_space(0.5, 2.0, log=True))


class _Root(ParamsModel):
    detect: _Part = Field(default_factory=_Part)
    count: int = Field(default=3, ge=0, le=9, json_schema_extra=tune_space(1, 6))


def test_disabled_parts_are_skipped_and_types_follow_the_field() -> None:
    assert [d.path for d in search_space(_Root(), stages=("detect", "count"))] == ["count"]
    dims = search_space(_Root(detect=_Part(enabled=True)), stages=("detect", "count"))
    assert [(d.path, d.kind, d.log, d.stage) for d in dims] == [
        ("detect.gain", "float", True, "detect"), ("count", "int", False, "count"),
    ]
    assert apply_values(_Root(), {"count": 4.6}).count == 5


def test_patterns_and_bad_values_are_refused_clearly() -> None:
    base = Params()
    assert [d.path for d in search_space(base, ["tracker.kalman.gate_*"])] == ["tracker.kalman.gate_chi2"]
    with pytest.raises(ValueError, match=r"'tracker\.kalmn\.\*' matches no tunable field"):
        search_space(base, ["tracker.kalmn.*"])
    with pytest.raises(ValidationError):
        apply_values(base, {"detect.pats.hold_fraction": 1.5})
    with pytest.raises(ValueError, match="low .* must be below high"):
        tune_space(2.0, 1.0)
    with pytest.raises(ValueError, match="log range needs low > 0"):
        tune_space(0.0, 1.0, log=True)
