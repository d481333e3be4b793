"""`create_app(settings)`: the FastAPI application (no work at import time).

The lifespan opens the services (database, jobs, sample sessions) on start and closes them on
stop; routes reach them as ``request.app.state.services``.
"""

from __future__ import annotations

import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI
from fastapi.responses import RedirectResponse
from fastapi_offline import FastAPIOffline

from app import app_version
from app.api import api_router
from app.api.deps import install_error_handlers
from app.events import EventBus
from app.security import install as install_security
from app.services import PipelineFactory, Services
from app.settings import Settings, load_settings

log = logging.getLogger(__name__)


def create_app(
    settings: Settings | None = None,
    pipeline_factory: PipelineFactory | None = None,
) -> FastAPI:
    """Build the app. ``settings`` default to `Settings()` (environment), read when called."""
    settings = settings if settings is not None else load_settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        services = Services.open(settings, EventBus(), pipeline_factory)
        app.state.settings = settings
        app.state.services = services
        services.start()
        # viz: start hub here (uses app.state.services; stop it below)
        from app.viz.hub import VizHub

        app.state.viz = VizHub.from_services(services)
        try:
            yield
        finally:
            # viz: stop hub here
            app.state.viz.close()
            services.close()

    # /docs and /redoc with Swagger UI / ReDoc served from the fastapi-offline package at
    # /static-offline-docs (no CDN: the API docs work without internet, like the dashboard)
    app = FastAPIOffline(
        title="EchoTrack",
        version=app_version(),
        description="Pedestrian detection, tracking and +1 s prediction from ultrasonic frames.",
        lifespan=lifespan,
    )
    install_error_handlers(app)
    # security: token / Host / Origin checks, security headers, storage errors (app/security.py);
    # raises app.security.InsecureBind for a non-loopback host without an access token.
    install_security(app, settings)
    app.include_router(api_router())
    # viz: include router here (viser page + websocket proxy, static files)
    from app.viz.proxy import make_router as viz_router

    app.include_router(viz_router())

    if not any(getattr(r, "path", None) == "/" for r in app.routes):

        @app.get("/", include_in_schema=False)
        def root() -> RedirectResponse:
            return RedirectResponse("/docs")

    return app
