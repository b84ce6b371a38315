"""FastAPI dependencies of the gateway, as ``Annotated`` aliases.

All are ``async def``: FastAPI runs a plain ``def`` dependency in a worker thread, a
handoff that cost more than the rest of a request's handling (measured: 16 thread
hops per completion, p50 0.83 ms against 0.41 ms once they run on the event loop).
"""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Path, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from sensorimotor.service.errors import NotFoundError, ServiceError
from sensorimotor.service.keys import NAME_PATTERN, is_valid_name
from sensorimotor_services.gateway.link import ZenohLink
from sensorimotor_services.gateway.settings import GatewaySettings


class InvalidNameError(ServiceError):
    code = "invalid_model"
    status = 422


async def get_settings(request: Request) -> GatewaySettings:
    return request.app.state.settings


async def get_link(request: Request) -> ZenohLink:
    return request.app.state.link


SettingsDep = Annotated[GatewaySettings, Depends(get_settings)]
LinkDep = Annotated[ZenohLink, Depends(get_link)]

_bearer = HTTPBearer(auto_error=False, description="the API token (SENSORIMOTOR_API_TOKEN); "
                     "required when the gateway is bound beyond loopback")


async def declare_bearer_scheme(credentials: Annotated[
        HTTPAuthorizationCredentials | None, Depends(_bearer)]) -> None:
    """Declare the bearer scheme in the OpenAPI document (the docs' "Authorize" button).

    The token itself is checked once, by the middleware's :class:`~.guards.TokenGuard`,
    before the body is read: a request without it never reaches a route.
    """


_NAME_DOC = "model name: 1-64 letters, digits, '_', '.' or '-'"


async def existing_model(name: Annotated[str, Path(description=_NAME_DOC,
                                             examples=["puma-ik"])]) -> str:
    """The name of a model to read or use; a name no model can have is 404."""
    if not is_valid_name(name):
        raise NotFoundError(f"no model can be named {name!r} ({_NAME_DOC})", where="name")
    return name


async def new_model(name: Annotated[str, Path(description=_NAME_DOC,
                                              examples=["parabola"])]) -> str:
    """The name of a model to create or replace; an invalid name is 422."""
    if not is_valid_name(name):
        raise InvalidNameError(f"{name!r} cannot name a model; pattern {NAME_PATTERN}",
                               where="name")
    return name


ModelName = Annotated[str, Depends(existing_model)]
NewModelName = Annotated[str, Depends(new_model)]
