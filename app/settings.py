"""Server settings (pydantic-settings, environment prefix ``ECHOTRACK_``).

Every limit the server enforces is a setting here, so deployments can tighten them:
``ECHOTRACK_DATA_DIR``, ``ECHOTRACK_MAX_UPLOAD_BYTES`` and so on. Nothing is read at import
time; call `Settings()` (or `load_settings`) when the server starts.
"""

from __future__ import annotations

import os
from pathlib import Path

from pydantic import Field, SecretStr
from pydantic_settings import BaseSettings, SettingsConfigDict


def default_data_dir() -> Path:
    """Per-user data directory: ``$XDG_DATA_HOME/echotrack`` or ``~/.local/share/echotrack``."""
    base = os.environ.get("XDG_DATA_HOME")
    root = Path(base) if base else Path.home() / ".local" / "share"
    return root / "echotrack"


def default_samples_dir() -> Path:
    """The repository's ``sample_sessions/`` folder (next to the ``app`` package)."""
    return Path(__file__).resolve().parents[1] / "sample_sessions"


class Settings(BaseSettings):
    """All server settings; each can be set as ``ECHOTRACK_<NAME>`` in the environment."""

    model_config = SettingsConfigDict(env_prefix="ECHOTRACK_", extra="ignore")

    data_dir: Path = Field(default_factory=default_data_dir, description="database + frames")
    host: str = Field(default="127.0.0.1", description="bind address")
    port: int = Field(default=8000, ge=0, le=65535)

    samples_dir: Path | None = Field(
        default_factory=default_samples_dir,
        description="sample sessions registered on first start (None/missing = none)",
    )
    register_samples: bool = Field(default=True, description="register sample sessions on first start")
    sample_default_runs: bool = Field(default=True, description="compute a default run per sample session")

    resume_interrupted_runs: bool = Field(
        default=True, description="re-queue batch runs a crash or shutdown interrupted"
    )
    workers: int = Field(default=2, ge=1, le=64, description="background job threads (one run each)")
    cache_bytes: int = Field(
        default=768 * 1024 * 1024, ge=0, description="decoded-frame cache budget (LRU over sessions)"
    )

    # Limits (issue 8 builds on these; each violation answers a 4xx naming the limit).
    max_upload_bytes: int = Field(default=1024 * 1024 * 1024, ge=1, description="one upload request")
    max_frame_bytes: int = Field(default=16 * 1024 * 1024, ge=1, description="one PNG frame")
    max_frames_per_session: int = Field(default=200_000, ge=1)
    max_pixels: int = Field(default=4_000_000, ge=1, description="decoded pixels per image")
    max_zip_members: int = Field(default=100_000, ge=1)
    max_zip_uncompressed_bytes: int = Field(default=4 * 1024 * 1024 * 1024, ge=1)
    max_results_per_request: int = Field(default=2000, ge=1, description="frames per /results page")
    live_queue_frames: int = Field(default=10_000, ge=1, description="backlog of a live stream")
    event_queue: int = Field(default=1000, ge=1, description="events buffered per websocket viewer")
    min_free_bytes: int = Field(
        default=64 * 1024 * 1024, ge=0,
        description="refuse writes (507) when the data dir's file system has less free space",
    )

    # Access (app/security.py, docs/reliability.md). A token is required to serve on any
    # address other than loopback; when set, every request must carry it.
    token: SecretStr | None = Field(default=None, description="access token (ECHOTRACK_TOKEN)")
    token_file: Path | None = Field(default=None, description="file holding the access token")
    allowed_hosts: list[str] = Field(
        default_factory=list,
        description="extra Host names accepted (besides loopback names) when bound to loopback",
    )
    cors_origins: list[str] = Field(
        default_factory=list, description="origins allowed cross-origin requests (CORS off if empty)"
    )

    def db_path(self) -> Path:
        return self.data_dir / "echotrack.db"


def load_settings(**overrides: object) -> Settings:
    """Settings from the environment with explicit overrides (None values are ignored)."""
    clean = {k: v for k, v in overrides.items() if v is not None}
    return Settings(**clean)  # type: ignore[arg-type]
