"""Params validation for the API: pydantic errors as field paths, refusing server file paths
and predictor settings the shipped LSTM cannot run with; `ParamsMixin` (defaults, schema,
validate).
"""

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence
from typing import Any

from pydantic import ValidationError

from app.services.errors import ParamsInvalid
from pipeline.config import Params


def params_errors(exc: ValidationError, prefix: Sequence[str | int] = ()) -> list[dict[str, Any]]:
    """Pydantic errors as {field: 'detect.pats.red_min', msg, type}."""
    out = []
    for e in exc.errors():
        loc = [*prefix, *e.get("loc", ())]
        out.append(
            {
                "field": ".".join(str(p) for p in loc) or "params",
                "loc": list(loc),
                "msg": str(e.get("msg", "")),
                "type": str(e.get("type", "")),
            }
        )
    return out


@functools.lru_cache(maxsize=1)
def _shipped_lstm_settings() -> tuple[float, float]:
    """(horizon_s, max_gap_s) the shipped LSTM was trained with (read once, on first use)."""
    from pipeline.predict.lstm import LSTMPredictor

    pred = LSTMPredictor.load()
    return pred.horizon_s, pred.max_gap_s


def check_api_params(params: Params) -> Params:
    """Reject params fields that name server files (requests never choose paths), and
    predictor settings the shipped LSTM cannot run with (422, before any run starts)."""
    errs = []
    pp = params.predictor
    if pp.kind == "lstm":
        horizon, max_gap = _shipped_lstm_settings()
        for got, want, name in ((pp.horizon_s, horizon, "horizon_s"), (pp.max_gap_s, max_gap, "max_gap_s")):
            if abs(got - want) > 1e-9:
                errs.append(
                    {
                        "field": f"predictor.{name}",
                        "loc": ["predictor", name],
                        "msg": f"the shipped LSTM was trained with {name} = {want:g}; got {got:g} "
                        "(use that value, or predictor kind cv / kalman)",
                        "type": "value_error",
                    }
                )
    for value, loc, hint in (
        (params.detect.exclusion.mask_path, ["detect", "exclusion", "mask_path"], "use detect.exclusion.polygons_m"),
        (params.predictor.model_path, ["predictor", "model_path"], "leave null for the shipped model"),
    ):
        if value is not None:
            errs.append(
                {
                    "field": ".".join(loc),
                    "loc": loc,
                    "msg": f"file paths are not accepted over the API; {hint}",
                    "type": "value_error",
                }
            )
    if errs:
        raise ParamsInvalid(errs)
    return params


def _deep_merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` with ``over`` laid on top: nested mappings merge key by key, anything else in
    ``over`` replaces ``base``'s value."""
    out = dict(base)
    for k, v in over.items():
        cur = out.get(k)
        out[k] = _deep_merge(cur, v) if isinstance(cur, Mapping) and isinstance(v, Mapping) else v
    return out


class ParamsMixin:
    """Default params, their JSON schema and validation of a request's params."""

    @staticmethod
    def default_params() -> Params:
        return Params()

    @staticmethod
    def params_schema() -> dict[str, Any]:
        return Params.model_json_schema()

    @staticmethod
    def validate_params(data: Any) -> Params:
        """Validate a (possibly partial) params mapping; `ParamsInvalid` names each bad field."""
        try:
            params = Params.model_validate(data)
        except ValidationError as exc:
            raise ParamsInvalid(params_errors(exc)) from exc
        return check_api_params(params)
