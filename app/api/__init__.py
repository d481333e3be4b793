"""REST and websocket routes (thin: each calls `app.services.Services`)."""

from __future__ import annotations

from fastapi import APIRouter

from app.api import autotune, params, runs, sessions, streams


def api_router() -> APIRouter:
    """All ``/api`` routes."""
    router = APIRouter(prefix="/api")
    router.include_router(sessions.router)
    router.include_router(streams.router)
    router.include_router(runs.router)
    router.include_router(params.router)
    router.include_router(autotune.router)
    return router
