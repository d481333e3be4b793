"""Parameter controls generated from the pydantic `Params` model (pure; no viser here).

`param_specs()` walks `pipeline.config.Params` and returns one `ParamSpec` per leaf field with
its kind (float / int / bool / choice / text), bounds from the field constraints, a slider step
and the default. The GUI groups them by stage (``detect.pats``, ``tracker``, ...).
"""

from __future__ import annotations

import math
import types
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal, Union, get_args, get_origin

import annotated_types
from pydantic import BaseModel

from pipeline.config import Params

Kind = Literal["float", "int", "bool", "choice", "text"]

# Slider ranges where a field has no upper (or lower) bound, by leaf name.
SOFT_MAX = {"eps_m": 0.6, "min_samples": 80, "area_factor": 10.0, "rim_px": 60, "min_extent_m": 1.5,
            "radius_m": 3.0, "blur_sigma_px": 20.0, "near_field_m": 3.0, "gate_m": 3.0,
            "confirm_hits": 10, "max_misses": 20, "protect_radius_m": 2.0, "score_max": 30,
            "red_min": 30, "blue_min": 29, "protect_cap": 30, "warmup_frames": 40, "horizon_s": 3.0,
            # liveness levels are grey levels (the tuned profile confirms at 12, floors at 5)
            "live_confirm_level": 40.0, "live_floor": 20.0, "red_min_level": 40.0}


@dataclass(frozen=True)
class ParamSpec:
    """One tunable leaf parameter.

    path: keys from the root, e.g. ("detect", "pats", "red_min"); group: "detect.pats";
    kind; lo/hi: slider bounds; step; default; choices (for "choice"); optional (None allowed);
    description.
    """

    path: tuple[str, ...]
    group: str
    kind: Kind
    default: Any
    lo: float | None = None
    hi: float | None = None
    step: float | None = None
    choices: tuple[str, ...] = ()
    optional: bool = False
    description: str = ""

    @property
    def key(self) -> str:
        return ".".join(self.path)

    @property
    def name(self) -> str:
        return self.path[-1]


def _bounds(meta: list[Any]) -> tuple[float | None, float | None, bool, bool]:
    lo = hi = None
    lo_strict = hi_strict = False
    for m in meta:
        if isinstance(m, annotated_types.Ge):
            lo = float(m.ge)  # type: ignore[arg-type]
        elif isinstance(m, annotated_types.Gt):
            lo, lo_strict = float(m.gt), True  # type: ignore[arg-type]
        elif isinstance(m, annotated_types.Le):
            hi = float(m.le)  # type: ignore[arg-type]
        elif isinstance(m, annotated_types.Lt):
            hi, hi_strict = float(m.lt), True  # type: ignore[arg-type]
    return lo, hi, lo_strict, hi_strict


def _nice_step(span: float, kind: Kind) -> float:
    if kind == "int":
        return 1.0
    raw = span / 200.0
    p = 10 ** math.floor(math.log10(raw)) if raw > 0 else 0.01
    for m in (1, 2, 5, 10):
        if raw <= m * p:
            return m * p
    return 10 * p


def param_specs(model: type[BaseModel] = Params, defaults: BaseModel | None = None, prefix: tuple[str, ...] = ()) -> list[ParamSpec]:
    """All leaf parameters of ``model`` in declaration order (lists such as polygons skipped)."""
    inst = defaults if defaults is not None else model()
    out: list[ParamSpec] = []
    for name, info in type(inst).model_fields.items():
        value = getattr(inst, name)
        path = prefix + (name,)
        if isinstance(value, BaseModel):
            out.extend(param_specs(type(value), value, path))
            continue
        ann = info.annotation
        optional = False
        origin = get_origin(ann)
        if origin in (Union, types.UnionType):
            args = [a for a in get_args(ann) if a is not type(None)]
            optional = len(args) < len(get_args(ann))
            ann = args[0] if len(args) == 1 else ann
            origin = get_origin(ann)
        group = ".".join(prefix) if prefix else "root"
        desc = info.description or ""
        if origin is Literal:
            out.append(ParamSpec(path, group, "choice", value, choices=tuple(str(a) for a in get_args(ann)), description=desc))
        elif ann is bool:
            out.append(ParamSpec(path, group, "bool", bool(value), description=desc))
        elif ann in (int, float):
            kind: Kind = "int" if ann is int else "float"
            lo, hi, lo_strict, _ = _bounds(list(info.metadata))
            soft = SOFT_MAX.get(name)
            if soft is not None and (hi is None or soft < hi):
                hi = max(soft, float(value))
            if hi is None:
                hi = max(1.0, float(value) * 4)
            if soft is None and hi > 20 * max(abs(float(value)), 1.0):
                hi = 5 * max(abs(float(value)), 1.0)
            if lo is None:
                lo = min(0.0, float(value))
            step = _nice_step(hi - lo, kind)
            if lo_strict:
                lo = min(lo + step, float(value))
            if kind == "int":
                lo, hi = float(math.ceil(lo)), float(math.floor(hi))
            out.append(ParamSpec(path, group, kind, value, lo=lo, hi=hi, step=step, description=desc))
        elif ann is str:
            out.append(ParamSpec(path, group, "text", value, optional=optional, description=desc))
        # lists / tuples (e.g. exclusion polygons) are edited elsewhere
    return out


def get_path(data: Mapping[str, Any], path: tuple[str, ...]) -> Any:
    cur: Any = data
    for k in path:
        cur = cur[k]
    return cur


def set_path(data: dict[str, Any], path: tuple[str, ...], value: Any) -> dict[str, Any]:
    """Copy of the nested dict ``data`` with ``path`` set to ``value``."""
    out = dict(data)
    if len(path) == 1:
        out[path[0]] = value
        return out
    out[path[0]] = set_path(dict(out.get(path[0], {})), path[1:], value)
    return out


def coerce(spec: ParamSpec, value: Any) -> Any:
    """A GUI value -> the field's type (ints rounded; empty optional text -> None)."""
    if spec.kind == "int":
        return int(round(float(value)))
    if spec.kind == "float":
        return float(value)
    if spec.kind == "bool":
        return bool(value)
    if spec.kind == "text":
        return None if spec.optional and (value is None or str(value).strip() == "") else str(value)
    return str(value)


def groups(specs: list[ParamSpec]) -> dict[str, list[ParamSpec]]:
    """Specs by group, in first-seen order."""
    out: dict[str, list[ParamSpec]] = {}
    for s in specs:
        out.setdefault(s.group, []).append(s)
    return out



