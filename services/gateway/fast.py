"""The hot route without FastAPI's routing: ``POST /v1/models/{name}/complete`` of a valid query.

Why (profile of the gateway under sequential completions, Zenoh replaced by a canned
reply so that only the ASGI stack runs, cProfile): FastAPI spent ~400 us per completion,
more than half of it in ``solve_dependencies`` (7 dependency solves: path name, settings,
link, bearer token, body), then route matching across the six routers. This path does
the same checks directly and costs ~40 us.

It answers only requests that the FastAPI route would answer with a Zenoh query: the
exact path, a JSON content type, a valid model name, and a body that parses
(``json.loads``, as FastAPI does) and validates against the very pydantic type the route
declares (:data:`~.models.CompletionQuery`, strict). The token was checked before, by the
middleware (:class:`~.guards.TokenGuard`): a request without it never gets here. Anything
else (a bad body, another content type, a trailing slash, another route) goes on to
FastAPI, which answers it as before, so every error, 404, 415 and 422 keeps its body.
After the query the replies are those of the route: the service's JSON with 200, or the
``error`` message of a :class:`ServiceError` (503, 504, 404 for an unknown model, ...).
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable

from pydantic import TypeAdapter

from sensorimotor.service import messages
from sensorimotor.service.errors import ServiceError
from sensorimotor.service.keys import is_valid_name
from sensorimotor_services.gateway.guards import request_header
from sensorimotor_services.gateway.models import CompletionQuery
from sensorimotor_services.gateway.settings import GatewaySettings

_COMPLETE_PATH = re.compile(r"^/v1/models/([^/]+)/complete$")
_QUERY = TypeAdapter(CompletionQuery)
_JSON = b"application/json"


class CompletionFastPath:
    """Decides whether a request may skip FastAPI, and answers it."""

    def __init__(self, settings: GatewaySettings) -> None:
        self.settings = settings
        self.served = 0
        """Requests answered here (tests check that the path is taken)."""

    def model_of(self, scope: dict) -> str | None:
        """The model a request may be answered for here, before its body is read; else None."""
        if scope["method"] != "POST" or scope.get("root_path"):
            return None
        match = _COMPLETE_PATH.match(scope["path"])
        if match is None or not is_valid_name(match.group(1)):
            return None
        content_type = request_header(scope, b"content-type")
        if content_type is None or content_type.split(b";")[0].strip().lower() != _JSON:
            return None
        return match.group(1)

    @staticmethod
    def valid(body: bytes) -> bool:
        """Whether FastAPI would accept ``body`` for the route (same parser, same type)."""
        try:
            _QUERY.validate_python(json.loads(body))
        except (ValueError, TypeError, RecursionError):  # ValidationError is a ValueError
            return False
        return True

    async def answer(self, link, name: str, body: bytes, send: Callable) -> None:
        """Ask the PSOM server and send its reply (or its error) as the route would."""
        try:
            payload = await link.ask(link.keys.psom_complete(name), body,
                                     self.settings.timeout_s)
            status = 200
        except ServiceError as exc:
            payload, status = messages.dumps(exc.to_body()), exc.status
        self.served += 1
        headers = [(b"content-length", str(len(payload)).encode()), (b"content-type", _JSON)]
        if status == 401:  # as handlers.on_service_error
            headers.append((b"www-authenticate", b"Bearer"))
        await send({"type": "http.response.start", "status": status, "headers": headers})
        await send({"type": "http.response.body", "body": payload})
