"""Write the bundled parameter profiles: ``python -m pipeline.detect.make_profiles``.

- ``dissertation.json``: the published method exactly (section III.C): its detection values
  (every detection field, explicitly), the ``nearest`` tracker (retired on the 4th consecutive
  miss, as the text says) and its +1 s LSTM predictor. The package defaults (`Params()`) are
  the best measured settings instead.
- ``tracking_tuned.json``: the package defaults written out in full (the recommended settings;
  the name is kept for the files and presets that refer to it).
- ``sim_tuned.json``: detection only (the tracker and predictor keep the package defaults):
  the dissertation's detection with the first simulator-tuned changes (docs/detection.md).
"""

from __future__ import annotations

import json
from typing import Any

from pipeline.config import Params
from pipeline.detect.params import DetectParams
from pipeline.detect.profiles import PROFILE_DIR

# the dissertation's detection values where the package defaults differ (section III.C: no
# faint-echo pass, no boundary foreground test, no blob splitting, no liveness, consolidation
# within 1.0 m keeping the largest candidate, the plain mean centroid)
DISSERTATION_DETECT: dict[str, Any] = {
    "preprocess": {"faint_ratio": 0.0, "faint_min_pixels": 200},
    "boundary": {"require_foreground": False},
    "split": {"enabled": False},
    "liveness": {"enabled": False, "red_detections": False},
    "consolidate": {"radius_m": 1.0, "representative": "largest"},
    "position": {"centroid": "mean", "range_offset_m": 0.0},
}

# the dissertation's tracker (III.C): nearest neighbour, gate 0.00-1.20 m per frame, 2
# consecutive hits to confirm, "retired after 4 consecutive misses", protection disc 0.5 m
DISSERTATION_TRACKER: dict[str, Any] = {
    "kind": "nearest",
    "nearest": {"gate_min_m": 0.0, "gate_m": 1.2, "confirm_hits": 2, "max_misses": 3, "protect_radius_m": 0.5},
}

# the dissertation's predictor: the Table III LSTM, +1 s
DISSERTATION_PREDICTOR: dict[str, Any] = {"kind": "lstm_dissertation", "model_path": None, "horizon_s": 1.0}

# detection changes of the `sim_tuned` profile relative to the dissertation's detection
SIM_TUNED: dict[str, Any] = {
    "boundary": {"require_foreground": True},
    "consolidate": {"radius_m": 0.35, "representative": "weighted_mean"},
    "position": {"centroid": "intensity", "range_offset_m": 0.08},
    "split": {"enabled": True},
}


def merged(base: dict[str, Any], changes: dict[str, Any]) -> dict[str, Any]:
    """``base`` with ``changes`` applied recursively (neither is modified)."""
    out = dict(base)
    for k, v in changes.items():
        out[k] = merged(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def detect_block(changes: dict[str, Any]) -> dict[str, Any]:
    """Every `DetectParams` field, the package defaults with ``changes`` applied."""
    return DetectParams.model_validate(merged(DetectParams().model_dump(mode="json"), changes)).model_dump(mode="json")


def _text(data: dict[str, Any]) -> str:
    Params.model_validate(data)  # never write a profile that does not load
    return json.dumps(data, indent=2) + "\n"


def profile_json(changes: dict[str, Any]) -> str:
    """A detection-only profile: ``{"detect": <every DetectParams field, the dissertation's
    detection with the changes applied>}``."""
    return _text({"detect": detect_block(merged(DISSERTATION_DETECT, changes))})


def dissertation_json() -> str:
    """The ``dissertation`` preset: detection, tracker (``kind`` nearest, every nearest field)
    and predictor as published."""
    tracker = {
        "kind": "nearest",
        "nearest": merged(Params().tracker.nearest.model_dump(mode="json"), DISSERTATION_TRACKER["nearest"]),
    }
    return _text(
        {"detect": detect_block(DISSERTATION_DETECT), "tracker": tracker, "predictor": dict(DISSERTATION_PREDICTOR)}
    )


def defaults_json() -> str:
    """The package defaults (`Params()`), every field."""
    return _text(Params().model_dump(mode="json"))


PROFILES = {
    "dissertation": dissertation_json,
    "tracking_tuned": defaults_json,
    "sim_tuned": lambda: profile_json(SIM_TUNED),
}


def main() -> None:
    PROFILE_DIR.mkdir(exist_ok=True)
    for name, make in PROFILES.items():
        (PROFILE_DIR / f"{name}.json").write_text(make(), encoding="utf-8")


if __name__ == "__main__":
    main()
