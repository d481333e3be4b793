"""Sensor configuration (Table I of the dissertation) and the root parameter model.

`SensorConfig` mirrors the imager settings; `Params` is the one validated parameter model of the
whole pipeline, made of one sub-model per stage (each owned by its stage package).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Literal, TypeVar

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from pipeline.detect.params import DetectParams
from pipeline.paramsbase import ParamsModel
from pipeline.predict.params import PredictorParams
from pipeline.track.params import TrackerParams


class SensorConfig(BaseModel):
    """Imager settings of the Calyo Pulse as configured in Table I.

    The Cartesian image covers ``fov_x`` x ``fov_y`` metres at ``pixel_size`` metres per pixel;
    row 0 is nearest the sensor (smallest y), column 0 is at ``fov_x[0]``. The imager itself works
    on a polar grid of range bins (``range_min``..``range_max`` in ``range_step``) by
    ``azimuth_steps`` azimuth steps between ``azimuth_min`` and ``azimuth_max`` (radians,
    0 = straight ahead along +y, positive towards +x).
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str = "calyo-pulse-lab"
    pixel_size: float = Field(0.010, ge=0.001, le=0.2, description="metres per pixel")
    fov_x: tuple[float, float] = (-3.0, 3.0)
    fov_y: tuple[float, float] = (0.1, 3.6)
    frame_rate_hz: float = Field(4.0, gt=0.0, le=100.0)
    range_min: float = Field(0.8, ge=0.0)
    range_max: float = Field(10.0, gt=0.0)
    range_step: float = Field(0.1, gt=0.0)
    azimuth_min: float = Field(-1.57, ge=-math.pi, le=math.pi)
    azimuth_max: float = Field(1.57, ge=-math.pi, le=math.pi)
    azimuth_steps: int = Field(150, ge=2, le=4096)
    roi_radius: float = Field(10.0, gt=0.0)
    cycles_per_frame: int = Field(20, ge=1)
    normalization_mode: Literal["norm2max"] = "norm2max"
    normalization_value: float = Field(0.02, gt=0.0)
    db_enabled: bool = True
    db_scale: float = Field(-20.0, lt=0.0)
    cfar_enabled: bool = True
    cfar_ratio: float = Field(1.0, gt=0.0)
    sensor_height_m: float = Field(0.595, ge=0.0, description="height above the floor")

    @model_validator(mode="after")
    def _check(self) -> SensorConfig:
        if not self.fov_x[0] < self.fov_x[1]:
            raise ValueError(f"fov_x: min {self.fov_x[0]} must be below max {self.fov_x[1]}")
        if not self.fov_y[0] < self.fov_y[1]:
            raise ValueError(f"fov_y: min {self.fov_y[0]} must be below max {self.fov_y[1]}")
        if not self.range_min < self.range_max:
            raise ValueError(
                f"range_min {self.range_min} must be below range_max {self.range_max}"
            )
        if not self.azimuth_min < self.azimuth_max:
            raise ValueError(
                f"azimuth_min {self.azimuth_min} must be below azimuth_max {self.azimuth_max}"
            )
        for label, span in (("fov_x", self.fov_x), ("fov_y", self.fov_y)):
            n = (span[1] - span[0]) / self.pixel_size
            if abs(n - round(n)) > 1e-6:
                raise ValueError(
                    f"{label}: span {span[1] - span[0]:.4f} m is not a whole number of "
                    f"{self.pixel_size} m pixels"
                )
        return self

    @property
    def width(self) -> int:
        """Image width in pixels (columns, along x)."""
        return round((self.fov_x[1] - self.fov_x[0]) / self.pixel_size)

    @property
    def height(self) -> int:
        """Image height in pixels (rows, along y; row 0 nearest the sensor)."""
        return round((self.fov_y[1] - self.fov_y[0]) / self.pixel_size)

    @property
    def frame_interval(self) -> float:
        """Nominal seconds between frames."""
        return 1.0 / self.frame_rate_hz

    @property
    def n_range_bins(self) -> int:
        """Number of polar range bins between range_min and range_max inclusive."""
        return int(round((self.range_max - self.range_min) / self.range_step)) + 1

    @classmethod
    def load(cls, path: str | Path) -> SensorConfig:
        """Load a sensor profile from a JSON or YAML file (errors name the file)."""
        return validate_mapping(cls, load_mapping(Path(path)), path)


class Params(ParamsModel):
    """Root parameter model of the pipeline: one sub-model per stage.

    Defaults are the best measured settings (the kalman tracker on the tuned detection
    settings, docs/tracking.md); the dissertation's method (detection, the ``nearest`` tracker
    and the predictor as published) is the bundled ``dissertation`` preset
    (``pipeline/profiles/dissertation.json``). Each stage model checks its own cross-field
    rules. ``Params.model_validate_json`` /
    ``model_dump_json`` round-trip exactly; unknown fields are rejected.
    """

    detect: DetectParams = Field(default_factory=DetectParams)
    tracker: TrackerParams = Field(default_factory=TrackerParams)
    predictor: PredictorParams = Field(default_factory=PredictorParams)

    @classmethod
    def load(cls, path: str | Path) -> Params:
        """Load params from a JSON or YAML file (errors name the file and the fields)."""
        return validate_mapping(cls, load_mapping(Path(path)), path)


class ConfigFileError(ValueError):
    """A profile or params file could not be read or parsed."""


_M = TypeVar("_M", bound=BaseModel)


def describe_validation(exc: ValidationError, prefix: str = "") -> str:
    """A pydantic error as one line per field: ``field.path: message (got value)``; the value
    is shown when it is a short scalar."""
    parts = []
    for e in exc.errors():
        loc = ".".join(str(x) for x in (prefix, *e.get("loc", ())) if str(x)) or "(top level)"
        val = e.get("input")
        got = ""
        if isinstance(val, (bool, int, float, str)) and len(repr(val)) <= 40:
            got = f" (got {val!r})"
        parts.append(f"{loc}: {e.get('msg', '')}{got}")
    return "; ".join(parts)


def validate_mapping(cls: type[_M], data: dict[str, Any], path: str | Path, prefix: str = "") -> _M:
    """``cls.model_validate(data)``, a failure raised as `ConfigFileError` naming the file and
    every bad field (``prefix``: where ``data`` sits in the root params, e.g. "detect")."""
    try:
        return cls.model_validate(data)
    except ValidationError as exc:
        raise ConfigFileError(f"{path}: invalid parameters: {describe_validation(exc, prefix)}") from exc


def check_file_fields(params: Params, source: str | Path) -> Params:
    """Refuse params whose file fields name missing files: ``predictor.model_path`` (whatever
    the kind: only lstm and lstm_dissertation read it, but a named file must exist) and
    ``detect.exclusion.mask_path``. Relative paths are resolved from
    the working directory (not from the params file); the `ConfigFileError` names ``source``
    (the params file), the field and the directory. Returns ``params``."""
    fields: list[tuple[str, str | None]] = [("detect.exclusion.mask_path", params.detect.exclusion.mask_path)]
    fields.append(("predictor.model_path", params.predictor.model_path))
    for name, value in fields:
        if value is not None and not Path(value).is_file():
            raise ConfigFileError(
                f"{source}: {name}: file {value!r} not found (relative paths are resolved from "
                f"the working directory, {Path.cwd()})"
            )
    return params


def load_mapping(path: Path, kind: str | None = None) -> dict[str, Any]:
    """The top-level mapping of a JSON or YAML file; errors name the file.

    ``kind``: "JSON" or "YAML"; by default YAML for ``.yaml``/``.yml`` files, else JSON.
    """
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigFileError(f"{path}: cannot read ({exc.strerror})") from exc
    except UnicodeDecodeError as exc:
        raise ConfigFileError(
            f"{path}: not UTF-8 text (byte 0x{exc.object[exc.start]:02x} at offset {exc.start}); "
            "expected a JSON or YAML file"
        ) from exc
    import yaml

    if kind is None:
        kind = "YAML" if path.suffix.lower() in (".yaml", ".yml") else "JSON"
    try:
        data = yaml.safe_load(text) if kind == "YAML" else json.loads(text)
    except (ValueError, yaml.YAMLError) as exc:
        raise ConfigFileError(f"{path}: not valid {kind}: {exc}") from exc
    if not isinstance(data, dict):
        raise ConfigFileError(f"{path}: expected a mapping at the top level, got {type(data).__name__}")
    return data
