"""Write the bundled detection profiles: ``python -m pipeline.detect.make_profiles``.

Each profile is a root `Params` JSON holding only the ``detect`` block (every detection field,
explicitly), so the tracker and predictor keep their own current defaults when it is loaded.
"""

from __future__ import annotations

import json
from typing import Any

from pipeline.detect.params import DetectParams
from pipeline.detect.profiles import PROFILE_DIR

# detection changes of the `sim_tuned` profile relative to the dissertation's defaults
SIM_TUNED: dict[str, Any] = {
    "boundary": {"require_foreground": True},
    "consolidate": {"radius_m": 0.35, "representative": "weighted_mean"},
    "position": {"centroid": "intensity", "range_offset_m": 0.08},
    "split": {"enabled": True},
}


def profile_json(changes: dict[str, Any]) -> str:
    """The profile text: ``{"detect": <every DetectParams field with the changes applied>}``."""
    dp = DetectParams.model_validate(changes)
    return json.dumps({"detect": dp.model_dump(mode="json")}, indent=2) + "\n"


def main() -> None:
    PROFILE_DIR.mkdir(exist_ok=True)
    (PROFILE_DIR / "sim_tuned.json").write_text(profile_json(SIM_TUNED), encoding="utf-8")


if __name__ == "__main__":
    main()
