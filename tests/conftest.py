"""Shared fixtures."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from pipeline.config import SensorConfig

REPO = Path(__file__).resolve().parents[1]


def _real_frames_dir() -> Path:
    """``$ECHOTRACK_REAL_FRAMES``, else ``../shared/real_frames`` beside the repo, else the
    workplace's ``/work/shared/real_frames`` (a clean clone elsewhere still finds them)."""
    env = os.environ.get("ECHOTRACK_REAL_FRAMES")
    if env:
        return Path(env)
    for cand in (REPO.parent / "shared" / "real_frames", Path("/work/shared/real_frames")):
        if cand.is_dir():
            return cand
    return REPO.parent / "shared" / "real_frames"


REAL_FRAMES = _real_frames_dir()

# Headless Chromium for the browser tests (Debian's package; never a downloaded browser).
CHROMIUM = os.environ.get("ECHOTRACK_CHROMIUM", "/usr/bin/chromium")
CHROME_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


@pytest.fixture(scope="session")
def playwright_sync() -> Iterator[Any]:
    """One Playwright driver for the whole run (a second sync driver cannot start while one
    runs: both would own the main thread's event loop)."""
    if not Path(CHROMIUM).exists():
        if os.environ.get("CI") or os.environ.get("ECHOTRACK_REQUIRE_BROWSER"):
            pytest.fail(f"{CHROMIUM} is missing (apt-get install -y chromium)")
        pytest.skip(f"{CHROMIUM} is not installed")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        yield p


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
