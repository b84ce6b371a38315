"""The hot route without FastAPI's routing: ``POST /v1/models/{name}/complete`` of a valid query.

Why (profile of the gateway under sequential completions, Zenoh replaced by a canned
reply so that only the ASGI stack runs, cProfile): FastAPI spent ~400 us per completion,
more than half of it in ``solve_dependencies`` (7 dependency solves: path name, settings,
link, bearer token, body), then route matching across the six routers. This path does
the same checks directly and costs ~40 us.

It answers only requests that the FastAPI route would answer with a Zenoh query: the
exact path, a JSON content type, a valid model name, the right token (when one is set),
and a body that parses (``json.loads``, as FastAPI does) and validates against the very
pydantic type the route declares (:data:`~.models.CompletionQuery`, strict). Anything
else (a bad body, a missing token, a trailing slash, another route) goes on to FastAPI,
which answers it as before, so every error, 401, 404, 413 and 422 keeps the body it had.
After the query the replies are those of the route: the service's JSON with 200, or the
``error`` message of a :class:`ServiceError` (503, 504, 404 for an unknown model, ...).
"""

from __future__ import annotations

import hmac
import json
import re
from collections.abc import Callable

from pydantic import TypeAdapter

from sensorimotor.service import messages
from sensorimotor.service.errors import ServiceError
from sensorimotor.service.keys import is_valid_name
from sensorimotor_services.gateway.models import CompletionQuery
from sensorimotor_services.gateway.settings import GatewaySettings

_COMPLETE_PATH = re.compile(r"^/v1/models/([^/]+)/complete$")
_QUERY = TypeAdapter(CompletionQuery)
_JSON = b"application/json"


class CompletionFastPath:
    """Decides whether a request may skip FastAPI, and answers it."""

    def __init__(self, settings: GatewaySettings) -> None:
        self.settings = settings
        token = settings.api_token.get_secret_value() if settings.api_token else None
        self._token = None if token is None else token.encode()
        self.served = 0
        """Requests answered here (tests check that the path is taken)."""

    def model_of(self, scope: dict) -> str | None:
        """The model a request may be answered for here, before its body is read; else None."""
        if scope["method"] != "POST" or scope.get("root_path"):
            return None
        match = _COMPLETE_PATH.match(scope["path"])
        if match is None or not is_valid_name(match.group(1)):
            return None
        content_type = authorization = None
        for name, value in scope.get("headers", ()):
            if name == b"content-type" and content_type is None:
                content_type = value
            elif name == b"authorization" and authorization is None:
                authorization = value
        if content_type is None or content_type.split(b";")[0].strip().lower() != _JSON:
            return None
        if self._token is not None and not self._token_ok(authorization):
            return None
        return match.group(1)

    def _token_ok(self, authorization: bytes | None) -> bool:
        if not authorization:
            return False
        scheme, _, given = authorization.partition(b" ")
        return scheme.lower() == b"bearer" and hmac.compare_digest(given.strip(), self._token)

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
