"""EchoTrack dashboard backend: FastAPI over the pipeline, SQLite storage, live streams.

Nothing happens at import time: build the app with `app.main.create_app(settings)`.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version


def app_version() -> str:
    """The installed package version (``echotrack``), or ``0.0.0+unknown`` when not installed."""
    try:
        return version("echotrack")
    except PackageNotFoundError:
        return "0.0.0+unknown"
