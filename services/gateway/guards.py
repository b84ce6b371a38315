"""What the gateway checks before it reads or parses a body: the bearer token, the content type.

The token is checked by :class:`TokenGuard` in the middleware, before the body is read:
a request without the right token gets 401 whatever its body (no 413, no 422 that would
tell an anonymous client anything about its body). Only the health check and the docs
are open. The content type is checked by :class:`JsonBodyRoute` once the route is known,
before FastAPI parses the body (FastAPI itself would hand a non-JSON body to the model as
bytes, and answer with a confusing 422).
"""

from __future__ import annotations

import hmac
from collections.abc import Callable, Coroutine, Iterable
from typing import Any

from fastapi import Request
from fastapi.responses import Response
from fastapi.routing import APIRoute

from sensorimotor.service.errors import ServiceError

JSON = "application/json"


def request_header(scope: dict, name: bytes) -> bytes | None:
    """The first value of request header ``name`` (lower case) in an ASGI ``scope``."""
    return next((v for k, v in scope.get("headers", ()) if k == name), None)


class UnauthorizedError(ServiceError):
    """The bearer token is missing or wrong."""

    code = "unauthorized"
    status = 401


class UnsupportedMediaTypeError(ServiceError):
    """A body that should be JSON came with another (or no) Content-Type."""

    code = "unsupported_media_type"
    status = 415


class BodyTimeoutError(ServiceError):
    """The request's body did not arrive in time (a stalled or very slow client)."""

    code = "request_timeout"
    status = 408


def unauthorized() -> UnauthorizedError:
    return UnauthorizedError("send the API token as 'Authorization: Bearer <token>'",
                             where="Authorization")


def bearer_matches(authorization: bytes | None, token: bytes) -> bool:
    """Whether an ``Authorization`` header value carries ``token`` (as FastAPI's HTTPBearer
    reads it: scheme ``Bearer`` in any case, one space, surrounding blanks ignored)."""
    if not authorization:
        return False
    scheme, _, given = authorization.partition(b" ")
    return scheme.lower() == b"bearer" and hmac.compare_digest(given.strip(), token)


def route_path(scope: dict) -> str:
    """The path that routing matches: ``path`` without ``root_path`` (as Starlette does)."""
    path, root = scope["path"], scope.get("root_path", "")
    if root and path.startswith(root) and (path == root or path[len(root)] == "/"):
        return path[len(root):]
    return path


class TokenGuard:
    """Refuses every request without the token, except on ``open_paths``."""

    def __init__(self, token: str | None, open_paths: Iterable[str]) -> None:
        self._token = None if token is None else token.encode()
        self.open_paths = frozenset(open_paths)

    def refusal(self, scope: dict) -> UnauthorizedError | None:
        """The error to answer ``scope`` with before reading its body; None to go on."""
        if self._token is None or route_path(scope) in self.open_paths:
            return None
        authorization = request_header(scope, b"authorization")
        return None if bearer_matches(authorization, self._token) else unauthorized()


def is_json(content_type: str | None) -> bool:
    """Whether a Content-Type is JSON: ``application/json`` or ``application/*+json``
    (the types FastAPI parses as JSON), with any parameters."""
    media = (content_type or "").split(";", 1)[0].strip().lower()
    return media == JSON or (media.startswith("application/") and media.endswith("+json"))


def require_json(content_type: str | None) -> None:
    """Raise :class:`UnsupportedMediaTypeError` unless ``content_type`` is JSON."""
    if is_json(content_type):
        return
    got = "no Content-Type" if not content_type else f"Content-Type {content_type[:60]!r}"
    raise UnsupportedMediaTypeError(
        f"the body must be JSON: send Content-Type: {JSON} (this request has {got}; "
        "curl -d sends application/x-www-form-urlencoded unless told "
        "-H 'content-type: application/json')", where="Content-Type")


class JsonBodyRoute(APIRoute):
    """A route whose body, when it takes one, must come as JSON (415 otherwise), checked
    before FastAPI reads the body."""

    def get_route_handler(self) -> Callable[[Request], Coroutine[Any, Any, Response]]:
        handler = super().get_route_handler()
        if self.body_field is None:
            return handler

        async def json_only(request: Request) -> Response:
            require_json(request.headers.get("content-type"))
            return await handler(request)

        return json_only
