"""The tuning search space, declared once on the params models' fields.

A field joins the search space with ``json_schema_extra=tune_space(low, high, log=..., step=...)``
on its ``Field(...)`` line (the params modules import `tune_space` from here: this module needs
pydantic only, no torch, no Optuna). `search_space(params)` walks a root `Params` and returns
one `SearchDim` per annotated field that is *active* in it:

- a sub-model with an ``enabled`` field that is False is skipped (its knobs change nothing);
- in a model with a ``kind`` field (``TrackerParams``), only the sub-model named by the kind is
  walked (``tracker.kalman`` when ``kind == "kalman"``).

A class used at two places (``detect.red`` and ``detect.blue`` are both ``ClusterParams``) gives
two independent dimensions. A dimension's stage is the first part of its path (``detect``,
``tracker``, ``predictor``). `apply_values` writes sampled values into a copy of the params and
validates the whole model (cross-field rules included).
"""

from __future__ import annotations

import fnmatch
import typing
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal, TypeVar

from pydantic import BaseModel

TUNE_KEY = "tune"


def tune_space(
    low: float, high: float, *, log: bool = False, step: float | None = None
) -> dict[str, Any]:
    """``json_schema_extra`` marking a numeric field as tunable between ``low`` and ``high``
    (inclusive; in the field's own units). ``log``: sample on a log scale (``low`` > 0).
    ``step``: grid step (int fields always step by whole numbers). The range must lie inside
    the field's own bounds (checked by the tests, which validate both ends)."""
    if not low < high:
        raise ValueError(f"tune_space: low ({low}) must be below high ({high})")
    if log and low <= 0:
        raise ValueError(f"tune_space: a log range needs low > 0, got {low}")
    if step is not None and step <= 0:
        raise ValueError(f"tune_space: step must be positive, got {step}")
    spec: dict[str, Any] = {"low": low, "high": high, "log": log}
    if step is not None:
        spec["step"] = step
    return {TUNE_KEY: spec}


@dataclass(frozen=True)
class SearchDim:
    """One tunable field. path: dotted location in the root params
    (``tracker.kalman.gate_chi2``); stage: its first part; kind: ``int`` or ``float``;
    low / high: inclusive range; log: log-scale sampling; step: grid step or None;
    default: the value in the params the space was read from."""

    path: str
    stage: str
    kind: Literal["int", "float"]
    low: float
    high: float
    log: bool
    step: float | None
    default: float

    def as_dict(self) -> dict[str, Any]:
        return {
            "path": self.path, "stage": self.stage, "kind": self.kind, "low": self.low,
            "high": self.high, "log": self.log, "step": self.step, "default": self.default,
        }


def _active_children(model: BaseModel) -> Iterable[tuple[str, Any, Any]]:
    """(name, FieldInfo, value) of the model's fields, skipping the sub-models of inactive kinds."""
    fields = type(model).model_fields
    kinds: tuple[Any, ...] = ()
    if "kind" in fields:
        kinds = typing.get_args(fields["kind"].annotation)
    for name, info in fields.items():
        value = getattr(model, name)
        if kinds and name in kinds and name != model.__dict__["kind"]:
            continue
        yield name, info, value


def _walk(model: BaseModel, prefix: str) -> Iterable[SearchDim]:
    if getattr(model, "enabled", True) is False:
        return
    for name, info, value in _active_children(model):
        path = f"{prefix}.{name}" if prefix else name
        if isinstance(value, BaseModel):
            yield from _walk(value, path)
            continue
        extra = info.json_schema_extra
        if not isinstance(extra, dict) or TUNE_KEY not in extra:
            continue
        spec = extra[TUNE_KEY]
        if not isinstance(spec, dict):
            raise TypeError(f"{path}: json_schema_extra[{TUNE_KEY!r}] must come from tune_space()")
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise TypeError(f"{path}: only int and float fields can be tuned, got {type(value).__name__}")
        kind: Literal["int", "float"] = "int" if isinstance(value, int) else "float"
        step = spec.get("step")
        yield SearchDim(
            path=path,
            stage=path.split(".", 1)[0],
            kind=kind,
            low=float(spec["low"]),
            high=float(spec["high"]),
            log=bool(spec["log"]),
            step=None if step is None else float(step),
            default=float(value),
        )


def search_space(
    params: BaseModel,
    include: Sequence[str] = (),
    stages: Sequence[str] = ("detect", "tracker"),
) -> list[SearchDim]:
    """The active tunable fields of ``params`` (see the module doc), in field order.

    include: shell-style patterns on the dotted path (``tracker.*``, ``detect.blue.eps_m``);
    empty = every annotated field. stages: the stages kept (the predictor does not change
    tracks, so the tracking objectives leave it out). Raises ValueError when a pattern matches
    no active field (a typo would otherwise tune nothing), naming the known paths.
    """
    dims = [d for d in _walk(params, "") if d.stage in stages]
    if not include:
        return dims
    chosen = [d for d in dims if any(fnmatch.fnmatchcase(d.path, p) for p in include)]
    for pattern in include:
        if not any(fnmatch.fnmatchcase(d.path, pattern) for d in dims):
            known = ", ".join(d.path for d in dims) or "none"
            raise ValueError(
                f"search space: {pattern!r} matches no tunable field of the active stages "
                f"{', '.join(stages)} (tunable: {known})"
            )
    return chosen


_P = TypeVar("_P", bound=BaseModel)


def apply_values(params: _P, values: Mapping[str, float]) -> _P:
    """A validated copy of ``params`` with each dotted path set to its value (ints rounded).

    Raises pydantic's ValidationError when the combination breaks a model rule, KeyError for a
    path that is not in the model."""
    data = params.model_dump()
    for path, value in values.items():
        parts = path.split(".")
        node = data
        for key in parts[:-1]:
            node = node[key]
        if parts[-1] not in node:
            raise KeyError(f"{path}: no such parameter")
        old = node[parts[-1]]
        node[parts[-1]] = int(round(value)) if isinstance(old, int) and not isinstance(old, bool) else float(value)
    return type(params).model_validate(data)
