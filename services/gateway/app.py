"""The gateway application: ``create_app(settings, zenoh_settings)``; nothing happens at import."""

from __future__ import annotations

import logging
import os
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import Depends, FastAPI

from sensorimotor import __version__
from sensorimotor.service.config import ZenohSettings
from sensorimotor_services.gateway import handlers
from sensorimotor_services.gateway.deps import declare_bearer_scheme
from sensorimotor_services.gateway.link import ZenohLink
from sensorimotor_services.gateway.middleware import GatewayMiddleware
from sensorimotor_services.gateway.routes import (
    arms,
    attention,
    completions,
    health,
    models,
    vision,
)
from sensorimotor_services.gateway.settings import GatewaySettings

log = logging.getLogger("sensorimotor.service.gateway")

DESCRIPTION = """\
The HTTP face of sensorimotor's Zenoh services:

- **completion** and **models**: completion queries on PSOM associative memories (partial
  vectors and weights), and the models they run on (PSOM server);
- **arms**: the simulated arms' descriptions, state, forward kinematics and moves (arm
  simulator);
- **vision**: objects recognised on the table camera, or in an image sent (vision service);
- **attention**: fingertips and hand posture in hand images (attention service).

Every request is passed to its service over Zenoh.

Errors are JSON: `{"error": {"code", "status", "message", "where"}}`.
"""


def create_app(settings: GatewaySettings, zenoh_settings: ZenohSettings, *,
               announce: bool = True) -> FastAPI:
    """Build the gateway; its Zenoh session opens in the lifespan (startup) and closes after.

    With ``announce=False`` the liveliness token waits for ``app.state.link.announce()``
    (called by ``sensorimotor serve gateway`` once uvicorn listens).
    """
    link = ZenohLink(zenoh_settings)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        link.open()
        if announce:
            link.announce()
        log.info("gateway started (pid %d): http://%s:%d, namespace %s, %s mode, connect %s",
                 os.getpid(), settings.host, settings.port, zenoh_settings.namespace,
                 zenoh_settings.mode, ",".join(zenoh_settings.connect) or "-")
        try:
            yield
        finally:
            link.close()
            log.info("gateway stopped")

    app = FastAPI(title="sensorimotor gateway", version=__version__, description=DESCRIPTION,
                  lifespan=lifespan)
    app.state.settings = settings
    app.state.link = link
    handlers.install(app)
    app.include_router(health.router)
    protected = [Depends(declare_bearer_scheme)]
    app.include_router(models.router, dependencies=protected)
    app.include_router(completions.router, dependencies=protected)
    for sensor_routes in (arms, vision, attention):
        app.include_router(sensor_routes.router, dependencies=protected)
    app.openapi = _documented_errors_only(app)
    app.add_middleware(GatewayMiddleware, settings=settings,
                       link_of=lambda scope: link if link.session is not None else None,
                       open_paths=open_paths(app))
    return app


def _documented_errors_only(app: FastAPI):
    """``app.openapi`` without FastAPI's automatic 422 (``HTTPValidationError``): every
    error the gateway sends is an ``ErrorBody``, and a route that can answer 422 says so
    with its own description (routes that cannot, e.g. a GET by name, are then left
    without one)."""
    build = app.openapi

    def openapi() -> dict:
        if app.openapi_schema is None:
            schema = build()
            for operations in schema["paths"].values():
                for operation in operations.values():
                    unprocessable = operation.get("responses", {}).get("422", {})
                    if "HTTPValidationError" in str(unprocessable):
                        del operation["responses"]["422"]
            for name in ("HTTPValidationError", "ValidationError"):
                schema.get("components", {}).get("schemas", {}).pop(name, None)
            app.openapi_schema = schema
        return app.openapi_schema

    return openapi


def open_paths(app: FastAPI) -> tuple[str, ...]:
    """The paths served without the token: the health check and the docs."""
    docs = (app.openapi_url, app.docs_url, app.swagger_ui_oauth2_redirect_url, app.redoc_url)
    return (*(route.path for route in health.router.routes), *(p for p in docs if p))
