"""The dissertation's detection values (the ``dissertation`` preset) for tests that check the
published method's behaviour; the package defaults are the tuned settings."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from pipeline.detect.make_profiles import merged
from pipeline.detect.params import DetectParams
from pipeline.detect.profiles import load_profile


def dissertation_detect(changes: Mapping[str, Any] | None = None) -> DetectParams:
    """The preset's `DetectParams` with ``changes`` (a nested mapping) applied."""
    base = load_profile("dissertation").detect.model_dump(mode="json")
    return DetectParams.model_validate(merged(base, dict(changes or {})))
