"""Asking services over Zenoh: queries that end in a reply or a typed error, and liveliness.

:func:`query` (blocking) and :func:`query_async` (asyncio) send one query and return
the parsed reply, or raise the :class:`~sensorimotor.service.errors.ServiceError`
the service answered, :class:`ServiceUnavailableError` when nobody answers the key,
or :class:`ServiceTimeoutError` when nobody answered in time. :class:`AliveServices`
follows the liveliness tokens of a namespace.
"""

from __future__ import annotations

import asyncio
import threading
import time
from typing import Any

import zenoh

from sensorimotor.service import messages
from sensorimotor.service.errors import (
    InternalServiceError,
    ServiceError,
    ServiceTimeoutError,
    ServiceUnavailableError,
    error_from_body,
)
from sensorimotor.service.keys import Keys

JSON = zenoh.Encoding.APPLICATION_JSON


class _Collector:
    """Keeps the first reply of a query; ``finish`` runs when Zenoh finalises the query."""

    def __init__(self, key: str, timeout: float) -> None:
        self.key = key
        self.timeout = timeout
        self.sent = time.monotonic()
        self.ok: bytes | None = None
        self.err: bytes | None = None

    def on_reply(self, reply: zenoh.Reply) -> None:
        if self.ok is not None or self.err is not None:
            return
        if reply.ok is not None:
            self.ok = reply.ok.payload.to_bytes()
        else:
            self.err = reply.err.payload.to_bytes()

    def outcome(self, parse: bool = True) -> Any:
        """The reply (parsed, or its bytes), or raise the error the query ended in."""
        if self.ok is not None:
            return messages.loads(self.ok) if parse else self.ok
        if self.err is not None:
            raise _error_of(self.err, self.key, self.timeout)
        if time.monotonic() - self.sent >= self.timeout * 0.99:
            raise _timeout(self.key, self.timeout)
        raise ServiceUnavailableError(f"no service answers {self.key}: is it running?",
                                      where=self.key)


def _timeout(key: str, timeout: float) -> ServiceTimeoutError:
    return ServiceTimeoutError(f"no answer on {key} within {timeout:g} s", where=key)


def _error_of(payload: bytes, key: str, timeout: float) -> ServiceError:
    try:
        body = messages.loads(payload)
    except ServiceError:
        body = None
    if isinstance(body, dict) and "error" in body:
        return error_from_body(body)
    if payload.strip().lower() == b"timeout":
        return _timeout(key, timeout)
    return InternalServiceError(f"{key} answered an error that is not ours: {payload[:200]!r}",
                                where=key)


def _payload(body: Any, payload: bytes | None) -> bytes | None:
    if payload is not None:
        return payload
    return None if body is None else messages.dumps(body)


def selector(key: str, parameters: str = "") -> str:
    """``key?parameters`` (just ``key`` without parameters)."""
    return f"{key}?{parameters}" if parameters else key


def query(session: zenoh.Session, key: str, body: Any = None, *, payload: bytes | None = None,
          timeout: float = 10.0, parameters: str = "") -> Any:
    """Send one query and wait for its reply (blocking).

    Parameters
    ----------
    body : JSON-able, optional
        The request document (or give ``payload``, JSON bytes already serialised).
    timeout : float
        Seconds to wait for an answer.
    parameters : str
        Selector parameters (``a=1;b=2``), e.g. who asks: the service records them in
        the exchange.
    """
    collector = _Collector(key, timeout)
    replies = session.get(selector(key, parameters), payload=_payload(body, payload),
                          encoding=JSON, timeout=timeout)
    for reply in replies:
        collector.on_reply(reply)
    return collector.outcome()


async def query_async(session: zenoh.Session, key: str, body: Any = None, *,
                      payload: bytes | None = None, timeout: float = 10.0,
                      parse: bool = True, parameters: str = "") -> Any:
    """Send one query and await its reply without blocking the event loop.

    With ``parse=False`` the reply comes back as the JSON bytes the service sent;
    ``parameters`` as for :func:`query`.
    """
    loop = asyncio.get_running_loop()
    done = loop.create_future()
    collector = _Collector(key, timeout)

    def finished() -> None:
        loop.call_soon_threadsafe(_resolve, done)

    # Profile (gateway under sequential HTTP load, py-spy --gil): Zenoh's default
    # ``indirect=True`` starts a Python thread for every query to run these two callbacks
    # (Thread.start / _set_tstate_lock in every request's profile). Both only keep bytes and
    # wake the loop, so they may run on Zenoh's own thread: a raw query measured p50 0.94 ->
    # 0.25 ms and 0.35 -> 0.20 ms of CPU (the gateway: 0.97 -> 0.82 ms of CPU per HTTP
    # completion). A plain timer replaces asyncio.wait_for, which wraps the future in a task.
    session.get(selector(key, parameters),
                zenoh.handlers.Callback(collector.on_reply, finished, indirect=False),
                payload=_payload(body, payload), encoding=JSON, timeout=timeout)
    # Zenoh finalises the query at its timeout; the guard only covers a finalisation lost
    # (collector.outcome then says timeout, as Zenoh would have).
    guard = loop.call_later(timeout + 1.0, _resolve, done)
    try:
        await done
    finally:
        guard.cancel()
    return collector.outcome(parse)


def _resolve(future: asyncio.Future) -> None:
    if not future.done():
        future.set_result(None)


class AliveServices:
    """The services of a namespace whose liveliness token is declared, kept up to date.

    Use as a context manager, or call :meth:`close`.
    """

    def __init__(self, session: zenoh.Session, keys: Keys) -> None:
        self.keys = keys
        self._alive: dict[str, int] = {}
        self._changed = threading.Condition()
        self._subscriber = session.liveliness().declare_subscriber(
            keys.alive_any(), self._on_sample, history=True)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        service = self.keys.service_of_alive_key(str(sample.key_expr))
        if service is None:
            return
        with self._changed:
            count = self._alive.get(service, 0)
            count = count + 1 if sample.kind == zenoh.SampleKind.PUT else max(count - 1, 0)
            if count:
                self._alive[service] = count
            else:
                self._alive.pop(service, None)
            self._changed.notify_all()

    def is_alive(self, service: str) -> bool:
        """Whether at least one instance of ``service`` holds its token."""
        with self._changed:
            return service in self._alive

    def names(self) -> list[str]:
        """The services alive now, sorted."""
        with self._changed:
            return sorted(self._alive)

    def wait_for(self, services: list[str] | tuple[str, ...], timeout: float,
                 alive: bool = True) -> bool:
        """Wait until every one of ``services`` is alive (or, with ``alive=False``, gone)."""
        def ready() -> bool:
            return all((s in self._alive) == alive for s in services)
        with self._changed:
            return self._changed.wait_for(ready, timeout)

    def close(self) -> None:
        self._subscriber.undeclare()

    def __enter__(self) -> AliveServices:
        return self

    def __exit__(self, *_exc) -> None:
        self.close()
