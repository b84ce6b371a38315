"""The gateway's side of Zenoh: one session, liveliness of the services, queries, recording.

The gateway never imports the PSOM server: everything goes through these queries.
Each query carries the selector parameters ``origin=gateway;request=<id>``, where
``<id>`` is the HTTP request's id (also in its recorded ``http-exchange``), so that a
replay pairs an HTTP exchange with the Zenoh exchange it caused exactly.
"""

from __future__ import annotations

import base64
import itertools
import logging
import os
from contextvars import ContextVar
from typing import Any

import zenoh

from sensorimotor.service import messages
from sensorimotor.service.client import AliveServices, query_async
from sensorimotor.service.config import ZenohSettings, open_session
from sensorimotor.service.errors import InvalidMessageError, ServiceUnavailableError
from sensorimotor.service.keys import GATEWAY_SERVICE, PSOM_SERVICE, Keys

log = logging.getLogger("sensorimotor.service.gateway")

SERVICE_NAME = GATEWAY_SERVICE
PSOM = PSOM_SERVICE
JSON = zenoh.Encoding.APPLICATION_JSON
ORIGIN_PARAMETER = "origin=gateway"

current_request: ContextVar[str | None] = ContextVar("sensorimotor_gateway_request",
                                                     default=None)
"""The id of the HTTP request being served (set by the middleware for its task)."""
_ids = itertools.count(1)
_ID_PREFIX = f"{os.getpid():x}.{os.urandom(3).hex()}"


def new_request_id() -> str:
    """An id unique to this gateway process and request (``<pid>.<random>-<n>``)."""
    return f"{_ID_PREFIX}-{next(_ids)}"


def query_parameters() -> str:
    """The selector parameters of a query made while serving the current request."""
    request = current_request.get()
    return ORIGIN_PARAMETER if request is None else f"{ORIGIN_PARAMETER};request={request}"


class ZenohLink:
    """Opened in the gateway's lifespan; closed when it ends."""

    def __init__(self, zenoh_settings: ZenohSettings) -> None:
        self.zenoh_settings = zenoh_settings
        self.keys: Keys = zenoh_settings.keys
        self.session: zenoh.Session | None = None
        self.alive: AliveServices | None = None
        self._token: Any = None
        self._http: zenoh.Publisher | None = None

    def open(self) -> None:
        self.session = open_session(self.zenoh_settings)
        self.alive = AliveServices(self.session, self.keys)
        self._http = self.session.declare_publisher(
            self.keys.http_exchange(), encoding=JSON,
            congestion_control=zenoh.CongestionControl.BLOCK)

    def announce(self) -> None:
        """Declare the gateway's liveliness token (once it accepts HTTP connections)."""
        if self.session is not None and self._token is None:
            self._token = self.session.liveliness().declare_token(self.keys.alive(SERVICE_NAME))

    def close(self) -> None:
        for entity in (self._token, self._http):
            if entity is not None:
                entity.undeclare()
        if self.alive is not None:
            self.alive.close()
        self._token = self._http = self.alive = None
        if self.session is not None:
            self.session.close()
            self.session = None

    def services(self) -> dict[str, bool]:
        """Alive services by name (the PSOM server always listed)."""
        names = self.alive.names() if self.alive else []
        return {PSOM: False, **{name: True for name in names}}

    async def ask(self, key: str, payload: bytes | None, timeout: float,
                  service: str = PSOM) -> bytes:
        """Query ``key`` and return the reply's JSON bytes; typed errors otherwise.

        A service whose liveliness token is absent answers 503 at once.
        """
        if self.session is None or self.alive is None:
            raise ServiceUnavailableError("the gateway is not connected to Zenoh")
        if not self.alive.is_alive(service):
            raise ServiceUnavailableError(
                f"the {service} service is not running (no liveliness token "
                f"{self.keys.alive(service)}); start it with 'sensorimotor up' or "
                f"'sensorimotor serve {service}'", where=service)
        return await query_async(self.session, key, payload=payload, timeout=timeout,
                                 parse=False, parameters=query_parameters())

    def recording(self) -> bool:
        """Whether anyone subscribes to the gateway's HTTP exchanges."""
        return self._http is not None and self._http.matching_status.matching

    def record(self, document: dict[str, Any], request_body: bytes | None,
               reply_body: bytes) -> None:
        """Publish one ``http-exchange``: the request body exactly, as its
        ``request_encoding`` says (None: refused before it was read), the reply body as
        JSON when it is JSON."""
        if self._http is None:
            return
        try:
            encoding, request_text = _request_text(request_body)
            head = messages.dumps({**document, "request_encoding": encoding})
            payload = (head[:-1] + b',"request_body":' + request_text
                       + b',"reply_body":' + _json_text(reply_body) + b"}")
            self._http.put(payload, encoding=JSON)
        except (zenoh.ZError, ValueError) as exc:
            log.warning("could not publish an HTTP exchange: %s", exc)


def _request_text(body: bytes | None) -> tuple[str, bytes]:
    """(``request_encoding``, the JSON text of ``request_body``) that gives ``body`` back
    byte for byte in meaning: a replay must send what was sent (an empty body and
    ``null``, or the JSON string ``"a"`` and the text ``a``, are different requests)."""
    if body is None:
        return "unread", b"null"
    if not body:
        return "none", b"null"
    try:
        messages.loads(body)
        return "json", body
    except InvalidMessageError:
        pass
    try:
        return "text", messages.dumps(body.decode("utf-8"))
    except (UnicodeDecodeError, InvalidMessageError):  # not UTF-8, or a lone surrogate
        return "base64", messages.dumps(base64.b64encode(body).decode("ascii"))


def _json_text(body: bytes) -> bytes:
    if not body:
        return b"null"
    try:
        messages.loads(body)
    except InvalidMessageError:
        return messages.dumps(body.decode("utf-8", "replace"))
    return body
