"""Shared fixtures."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from pipeline.config import SensorConfig

REPO = Path(__file__).resolve().parents[1]
REAL_FRAMES = Path(os.environ.get("ECHOTRACK_REAL_FRAMES", REPO.parent / "shared" / "real_frames"))


@pytest.fixture
def sensor() -> SensorConfig:
    return SensorConfig()


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


def real_frame_paths() -> list[Path]:
    """The three real frames, or skip with a reason (never in CI, which has ../shared)."""
    if not REAL_FRAMES.is_dir():
        if os.environ.get("CI"):
            pytest.fail(f"real frames folder {REAL_FRAMES} is missing in CI")
        pytest.skip(f"real frames folder {REAL_FRAMES} is absent on this machine")
    paths = sorted(REAL_FRAMES.glob("*.png"))
    if not paths:
        pytest.fail(f"{REAL_FRAMES} holds no PNG frames")
    return paths
