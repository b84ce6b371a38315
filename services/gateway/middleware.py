"""The gateway's one ASGI middleware: the token (401), body limits (413), the exchange record.

A request without the right token (when the gateway has one) gets 401 before its body
is read (:class:`~.guards.TokenGuard`). uvicorn has no body-size limit of its own, so
the body is read here, up to the limit of its route (model uploads and batches may be
larger than the rest), and handed to the application; a larger one gets 413 without
being read to the end, and one that has not arrived within ``body_timeout_s`` 408 (nor
does uvicorn time out a stalled body: 150 clients stopping mid-body held their
connections for good).
When someone subscribes to the gateway's exchange key, each request and response
(method, path, status, bodies, latency, request id) is published once the response is
sent. Each request gets an id that its Zenoh queries carry (see :mod:`.link`).
"""

from __future__ import annotations

import asyncio
import re
import time
from collections.abc import Awaitable, Callable
from typing import Any

from sensorimotor.service import messages
from sensorimotor.service.errors import PayloadTooLargeError, ServiceError
from sensorimotor_services.gateway.fast import CompletionFastPath
from sensorimotor_services.gateway.guards import (
    BodyTimeoutError,
    TokenGuard,
    request_header,
    route_path,
)
from sensorimotor_services.gateway.link import current_request, new_request_id
from sensorimotor_services.gateway.settings import GatewaySettings

ASGIApp = Callable[[dict, Callable, Callable], Awaitable[None]]
_MODEL_PATH = re.compile(r"^/v1/models/[^/]+/?$")
_BATCH_PATH = re.compile(r"^/v1/models/[^/]+/complete-batch/?$")


def body_limit(settings: GatewaySettings, method: str, path: str) -> int:
    """The largest body accepted for ``method`` ``path``."""
    if method == "PUT" and _MODEL_PATH.match(path):
        return settings.max_model_body_bytes
    if method == "POST" and _BATCH_PATH.match(path):
        return settings.max_batch_body_bytes
    return settings.max_body_bytes


class GatewayMiddleware:
    """Checks the token, reads the body within its limit, runs the app, records the exchange."""

    def __init__(self, app: ASGIApp, settings: GatewaySettings,
                 link_of: Callable[[dict], Any], open_paths: tuple[str, ...] = ()) -> None:
        """``open_paths`` are served without the token (the health check, the docs)."""
        self.app = app
        self.settings = settings
        self.link_of = link_of
        token = settings.api_token.get_secret_value() if settings.api_token else None
        self.guard = TokenGuard(token, open_paths)
        self.fast = CompletionFastPath(settings)

    async def __call__(self, scope: dict, receive: Callable, send: Callable) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        started = time.time_ns()
        link = self.link_of(scope)
        recording = link is not None and self.settings.record_http and link.recording()
        status = 500
        reply = bytearray()

        async def send_and_keep(message: dict) -> None:
            nonlocal status
            if message["type"] == "http.response.start":
                status = message["status"]
            elif message["type"] == "http.response.body" and recording:
                reply.extend(message.get("body", b""))
            await send(message)

        request_id = new_request_id()
        body = await self._answer(scope, receive, send_and_keep, link, request_id)
        if recording:
            replied = time.time_ns()
            link.record({
                "method": scope["method"], "path": scope["path"],
                "query": scope.get("query_string", b"").decode("latin-1"),
                "content_type": _text(request_header(scope, b"content-type")),
                "status": status,
                "request_time": messages.stamp(started), "reply_time": messages.stamp(replied),
                "latency_ms": (replied - started) / 1e6, "request_id": request_id,
            }, body, bytes(reply))

    async def _answer(self, scope: dict, receive: Callable, send: Callable, link: Any,
                      request_id: str) -> bytes | None:
        """Answer the request: 401 before reading the body, 413, or on the fast path or
        through the application; return the body read (None when refused before it was
        read: the recording then says so)."""
        refusal = self.guard.refusal(scope)
        if refusal is not None:
            await _send_error(send, refusal, [(b"www-authenticate", b"Bearer")])
            return None
        limit = body_limit(self.settings, scope["method"], route_path(scope))
        fast_model = self.fast.model_of(scope) if link is not None else None
        try:
            async with asyncio.timeout(self.settings.body_timeout_s):
                body = await _read_body(scope, receive, limit)
        except TimeoutError:
            await _send_error(send, BodyTimeoutError(
                f"the body did not arrive within {self.settings.body_timeout_s:g} s; send it "
                "whole"), [(b"connection", b"close")])
            return None
        if body is None:
            await _too_large(send, limit)
            return None
        token = current_request.set(request_id)
        try:
            if fast_model is not None and self.fast.valid(body):
                await self.fast.answer(link, fast_model, body, send)
            else:
                await self.app(scope, _replay(body, receive), send)
        finally:
            current_request.reset(token)
        return body


def _text(value: bytes | None) -> str | None:
    return None if value is None else value.decode("latin-1")


async def _read_body(scope: dict, receive: Callable, limit: int) -> bytes | None:
    """The whole request body, or None as soon as it is known to exceed ``limit``."""
    length = request_header(scope, b"content-length")
    if length is not None:
        try:
            if int(length) > limit:
                return None
        except ValueError:
            pass
    chunks, size, more = [], 0, True
    while more:
        message = await receive()
        if message["type"] != "http.request":  # the client went away
            break
        chunk = message.get("body", b"")
        size += len(chunk)
        if size > limit:
            return None
        chunks.append(chunk)
        more = message.get("more_body", False)
    return b"".join(chunks)


def _replay(body: bytes, receive: Callable) -> Callable:
    """A ``receive`` that gives the app the body already read, then waits for disconnect."""
    sent = False

    async def replay() -> dict:
        nonlocal sent
        if not sent:
            sent = True
            return {"type": "http.request", "body": body, "more_body": False}
        return await receive()

    return replay


async def _too_large(send: Callable, limit: int) -> None:
    error = PayloadTooLargeError(f"the body is larger than this route's limit of {limit} bytes; "
                                 "send less (e.g. split a batch) or raise the limit")
    await _send_error(send, error, [(b"connection", b"close")])


async def _send_error(send: Callable, error: ServiceError,
                      headers: list[tuple[bytes, bytes]]) -> None:
    """Answer with ``error``'s body (schema ``error``), as the exception handlers do."""
    payload = messages.dumps(error.to_body())
    await send({"type": "http.response.start", "status": error.status, "headers": [
        (b"content-type", b"application/json"), (b"content-length", str(len(payload)).encode()),
        *headers]})
    await send({"type": "http.response.body", "body": payload})
