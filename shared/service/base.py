"""The small base every sensorimotor service is built on.

A service subclasses :class:`Service`, gives itself a ``name`` and declares what it
answers in :meth:`Service.setup`::

    class Echo(Service):
        name = "echo"

        def setup(self) -> None:
            self.queryable(self.keys.namespace + "/echo", self.echo, operation="echo")

        def echo(self, request: Request) -> dict:
            return {"echo": request.body}

    Echo(local_settings()).run()         # until SIGINT or SIGTERM

What the base does for every service:

- queries are answered on worker threads (never on Zenoh's dispatcher thread), in
  *lanes*: a slow lane (batches) cannot starve the fast one, and a lane with too
  many queries waiting answers ``overloaded`` at once instead of queueing forever;
- the request is parsed strictly and validated against its schema, the reply too;
  any exception becomes a structured ``error`` reply and every query is answered
  and dropped (a Query kept alive would leave the caller waiting for its timeout);
- every exchange is published on ``<ns>/exchange/<service>/<operation>``
  (schema ``exchange``) for the recorder, only when someone subscribes;
- a liveliness token ``<ns>/alive/<service>`` while it runs;
- clean shutdown on SIGINT/SIGTERM, and one log line at start and one at stop.
"""

from __future__ import annotations

import logging
import os
import queue
import signal
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

import zenoh

from sensorimotor.errors import SensorimotorError
from sensorimotor.service import messages
from sensorimotor.service.client import AliveServices
from sensorimotor.service.config import ZenohSettings, open_session
from sensorimotor.service.errors import (
    InternalServiceError,
    InvalidMessageError,
    OverloadedError,
    PayloadTooLargeError,
    ServiceError,
    ServiceUnavailableError,
)
from sensorimotor.service.keys import Keys

JSON = zenoh.Encoding.APPLICATION_JSON
LOOK_AROUND_S = 3.0
"""Seconds after start at which a service warns if it reached no one (a peer keeps trying
silently; an operator would not see it)."""
ALONE_CHECK_S = 2.0
"""Longest wait, at start, for the answer whether another instance serves the namespace
(the answer comes at once when none does)."""
FAST, SLOW = "fast", "slow"


@dataclass
class Request:
    """One query as a handler sees it.

    Attributes
    ----------
    key : str
        The key expression that was queried (concrete: wildcard queries are refused
        unless the operation serves a concrete key of its own).
    parameters : str
        The selector parameters (``a=1;b=2``), usually empty.
    body : Any
        The parsed JSON payload (validated against the operation's schema), None if empty
        or if the operation takes its payload unparsed (``parse=False``).
    raw : bytes
        The payload as received.
    received_ns : int
        When the query arrived (ns since the epoch).
    model : str or None
        Set by the handler to the model the request is about; goes into the exchange.
    """

    key: str
    parameters: str
    body: Any
    received_ns: int
    raw: bytes = b""
    model: str | None = None
    parsed: bool = False
    """Whether the payload is known to be JSON (then it goes into the exchange as it came);
    a handler of an unparsed operation sets it once it has parsed the payload."""


Handler = Callable[[Request], Any]


@dataclass(frozen=True)
class Operation:
    """A queryable of a service: its key, handler, schemas and lane."""

    name: str
    key: str
    handler: Handler
    request_schema: str | None = None
    reply_schema: str | None = None
    lane: str = FAST
    parse: bool = True


class _Workers:
    """Threads that run submitted calls in order of arrival: what the lanes used of
    ThreadPoolExecutor, without its Future, work item and condition per call (profile of the
    PSOM server under sequential completions, py-spy --gil: submit, Future and _worker were
    ~10 % of the GIL time of a request; the answers need no Future, they reply by themselves).
    """

    def __init__(self, threads: int, name: str, log: logging.Logger) -> None:
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._closed = False
        self.log = log
        self._threads = [threading.Thread(target=self._run, name=f"{name}_{i}", daemon=True)
                         for i in range(threads)]
        for thread in self._threads:
            thread.start()

    def submit(self, fn: Callable[..., None], *args: Any) -> None:
        """Queue ``fn(*args)``; RuntimeError once shut down (as ThreadPoolExecutor)."""
        with self._lock:
            if self._closed:
                raise RuntimeError("cannot submit after shutdown")
            self._queue.put((fn, args))

    def shutdown(self, wait: bool = True) -> None:
        """Take no more calls; those queued still run; with ``wait``, until they have."""
        with self._lock:
            if not self._closed:
                self._closed = True
                for _ in self._threads:
                    self._queue.put(None)
        if wait:
            for thread in self._threads:
                if thread is not threading.current_thread():
                    thread.join()

    def _run(self) -> None:
        while (item := self._queue.get()) is not None:
            fn, args = item
            try:
                fn(*args)
            except Exception:  # a bug in a call (answers catch their own): log, keep working
                self.log.exception("a worker call failed")


class _Lane:
    """Worker threads and a bound on the queries running or waiting in them."""

    def __init__(self, executor: _Workers, capacity: int) -> None:
        self.executor = executor
        self.capacity = capacity
        self.pending = 0
        self.dropped = 0  # subscriptions: samples refused while full
        self._lock = threading.Lock()

    def try_acquire(self) -> bool:
        with self._lock:
            if self.pending >= self.capacity:
                return False
            self.pending += 1
            return True

    def release(self) -> None:
        with self._lock:
            self.pending -= 1


@dataclass(frozen=True)
class ServiceOptions:
    """Tuning of the base (the defaults suit a small machine)."""

    lanes: Mapping[str, int] = field(default_factory=lambda: {FAST: 4, SLOW: 1})
    """Lanes and their threads: ``fast`` for single queries, ``slow`` for batches; a service
    may add its own (e.g. one for uploads, so that they never wait behind a batch)."""
    max_pending: int = 512
    """Queries waiting per lane before new ones get an ``overloaded`` error."""
    max_request_bytes: int = 64 * 1024 * 1024
    """Largest query payload; a larger one is answered ``payload_too_large`` unparsed."""
    validate_replies: bool = True
    """Check each reply against its schema before sending it (cheap: jsonschema-rs)."""


class Service:
    """Base of every service; see the module documentation."""

    name: ClassVar[str] = ""
    one_per_namespace: ClassVar[bool] = True
    """Whether a second instance on the namespace is a mistake worth a warning (two PSOM
    servers both answer queries, and an upload may reach only one); not so for a recorder."""

    def __init__(self, zenoh_settings: ZenohSettings, options: ServiceOptions | None = None):
        if not self.name:
            raise TypeError(f"{type(self).__name__} must set the class attribute 'name'")
        self.zenoh_settings = zenoh_settings
        self.keys: Keys = zenoh_settings.keys
        self.options = options or ServiceOptions()
        self.log = logging.getLogger(f"sensorimotor.service.{self.name}")
        self._session: zenoh.Session | None = None
        self._operations: list[Operation] = []
        self._declared: list[Any] = []
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._publishers_lock = threading.Lock()
        self._lanes: dict[str, _Lane] = {}
        self._token: Any = None
        self._stopping = threading.Event()
        self._started_at = 0.0
        self._look_around: threading.Timer | None = None
        self._count_lock = threading.Lock()
        self.answered = 0
        self.failed = 0

    # -- to override ------------------------------------------------------------------------
    def setup(self) -> None:
        """Declare queryables and subscribers (called once the session is open)."""

    def teardown(self) -> None:
        """Release what :meth:`setup` acquired beyond Zenoh declarations."""

    def interrupt(self) -> None:
        """Called first when stopping: make long handlers give up (e.g. stop worker processes)
        so that stopping does not wait for them."""

    def describe(self) -> str:
        """A few words for the start log line."""
        return ""

    # -- declarations -----------------------------------------------------------------------
    @property
    def session(self) -> zenoh.Session:
        if self._session is None:
            raise ServiceUnavailableError(f"service {self.name} is not started")
        return self._session

    def pending(self, lane: str) -> int:
        """Queries of ``lane`` running or waiting now."""
        state = self._lanes.get(lane)
        return 0 if state is None else state.pending

    @property
    def stopping(self) -> bool:
        """True once the service is shutting down (long handlers should give up)."""
        return self._stopping.is_set()

    def queryable(self, key: str, handler: Handler, *, operation: str,
                  request_schema: str | None = None, reply_schema: str | None = None,
                  lane: str = FAST, parse: bool = True) -> None:
        """Answer queries on ``key`` with ``handler`` (see :class:`Request`).

        ``handler`` returns the reply document or raises; a :class:`ServiceError` becomes
        its own error reply, any other library error an ``invalid_request`` one. With
        ``parse=False`` the handler gets the payload unparsed (``request.raw``) and may
        return the reply already serialised (``bytes``), e.g. when it hands the work to
        another process; it then parses and validates by itself.
        """
        if lane not in self.options.lanes:
            raise ValueError(f"no lane {lane!r}; the lanes are {sorted(self.options.lanes)}")
        op = Operation(operation, key, handler, request_schema, reply_schema, lane, parse)
        self._operations.append(op)
        # complete: the base answers every key the queryable matches (an error at worst), so
        # a querier may ask this one alone. Not complete, every query also went through the
        # router (measured 0.06 ms of router CPU per completion, 0 once complete).
        self._declared.append(self.session.declare_queryable(
            key, lambda query: self._on_query(op, query), complete=True))

    def subscribe(self, key: str, callback: Callable[[str, Any], None], *,
                  schema: str | None = None) -> None:
        """Call ``callback(key, document)`` for each sample on ``key``, in order, off the
        dispatcher thread; samples that fail parsing or validation are logged and dropped.

        At most ``options.max_pending`` samples wait or run; while the callback is that far
        behind, new samples are dropped (counted in :meth:`dropped`, logged), so a slow
        callback never grows memory without bound or stalls Zenoh's dispatcher.
        """
        lane = _Lane(_Workers(1, f"{self.name}-sub", self.log), self.options.max_pending)
        self._lanes[f"sub:{key}:{len(self._lanes)}"] = lane

        def on_sample(sample: zenoh.Sample) -> None:
            if not lane.try_acquire():
                lane.dropped += 1
                if worth_logging(lane.dropped):
                    self.log.warning("subscription %s is %d samples behind: dropped %d so far",
                                     key, lane.capacity, lane.dropped)
                return
            key_text, raw = str(sample.key_expr), sample.payload.to_bytes()
            try:
                lane.executor.submit(self._deliver, lane, callback, schema, key_text, raw)
            except RuntimeError:  # stopping: the executor no longer takes work
                lane.release()

        self._declared.append(self.session.declare_subscriber(key, on_sample))

    def dropped(self, key: str) -> int:
        """Samples of the subscription(s) on ``key`` dropped because the callback lagged."""
        return sum(lane.dropped for name, lane in self._lanes.items()
                   if name.startswith(f"sub:{key}:"))

    def publish(self, key: str, document: Any, *, schema: str | None = None) -> None:
        """Publish ``document`` as JSON on ``key`` (validated against ``schema`` if given)."""
        if schema is not None:
            messages.validate(schema, document)
        self._publisher(key).put(messages.dumps(document), encoding=JSON)

    # -- life cycle -------------------------------------------------------------------------
    def start(self) -> None:
        """Open the session, declare everything, then announce liveliness."""
        self._started_at = time.monotonic()
        for lane, workers in self.options.lanes.items():
            self._lanes[lane] = _Lane(_Workers(workers, f"{self.name}-{lane}", self.log),
                                      self.options.max_pending)
        self._session = open_session(self.zenoh_settings)
        others = self._watch_for_others()
        try:
            self.setup()
            self._warn_if_not_alone(others)
            self._token = self.session.liveliness().declare_token(self.keys.alive(self.name))
        except BaseException:
            self._stop_watching(others)
            self._close()
            raise
        self._stop_watching(others)
        s = self.zenoh_settings
        self.log.info("%s started (pid %d): namespace %s, %s mode, connect %s, listen %s, "
                      "%d queryables%s", self.name, os.getpid(), s.namespace, s.mode,
                      ",".join(s.connect) or "-", ",".join(s.listen_endpoints()) or "-",
                      len(self._operations), f", {self.describe()}" if self.describe() else "")
        self._look_around = threading.Timer(LOOK_AROUND_S, self._warn_if_unconnected)
        self._look_around.daemon = True
        self._look_around.start()

    def _watch_for_others(self) -> AliveServices | None:
        """A liveliness subscriber (with history) for the other instances of this service,
        declared before :meth:`setup` so that its answer has the set-up's time to come."""
        if not self.one_per_namespace:
            return None
        try:
            return AliveServices(self.session, self.keys)
        except (zenoh.ZError, RuntimeError) as exc:  # the query after the set-up still looks
            self.log.debug("could not watch for other instances: %s", exc)
            return None

    def _stop_watching(self, others: AliveServices | None) -> None:
        """Undeclare the start's watch for other instances (quietly: it only ever warned)."""
        if others is None:
            return
        try:
            others.close()
        except (zenoh.ZError, RuntimeError) as exc:
            self.log.debug("could not stop watching for other instances: %s", exc)

    def _warn_if_not_alone(self, others: AliveServices | None) -> None:
        """Before its own token: warn when another instance of this service already serves
        the namespace (tokens of one key are answered as one, so it must ask first).

        Two looks, either suffices: the subscriber declared before the set-up, and one
        liveliness query now. A query alone missed the other instance in full test runs
        on a busy 2-core machine (twice, with 0.5 s and with 2 s to answer); the replay's
        own check had missed a running service the same way.
        """
        if not self.one_per_namespace:
            return
        try:
            seen = others is not None and others.is_alive(self.name)
            if not seen:
                seen = bool(list(self.session.liveliness().get(self.keys.alive(self.name),
                                                               timeout=ALONE_CHECK_S)))
        except (zenoh.ZError, RuntimeError) as exc:
            self.log.debug("could not look for other instances: %s", exc)
            return
        if seen:
            self.log.warning("another %s service already serves namespace %s: queries go to "
                             "either, and state (uploads, arm targets) may reach only one; "
                             "stop one or give it another --namespace", self.name,
                             self.zenoh_settings.namespace)

    def _warn_if_unconnected(self) -> None:
        """A few seconds after start: warn when nothing answers at the endpoints (a peer
        keeps trying silently)."""
        session, s = self._session, self.zenoh_settings
        if session is None or self.stopping or not s.connect:
            return
        try:
            reached = list(session.info.routers_zid()) or list(session.info.peers_zid())
        except (zenoh.ZError, RuntimeError) as exc:  # the session closed meanwhile
            self.log.debug("could not look at the connections: %s", exc)
            return
        if not reached:
            self.log.warning("nothing answers at %s yet (still trying): is a router running "
                             "there? start one with 'sensorimotor serve router'",
                             ",".join(s.connect))

    def stop(self) -> None:
        """Withdraw liveliness, finish or refuse what is queued, close the session."""
        if self._session is None:
            return
        self._stopping.set()
        if self._look_around is not None:
            self._look_around.cancel()
        if self._token is not None:
            self._token.undeclare()
            self._token = None
        self.interrupt()
        self._close()
        self.log.info("%s stopped after %.1f s: %d queries answered, %d with an error",
                      self.name, time.monotonic() - self._started_at, self.answered, self.failed)

    def _close(self) -> None:
        # No new queries; those already taken finish, and their exchanges are still published
        # (the exchange publishers go only after the lanes are done: a recording kept them).
        self._undeclare(reversed(self._declared))
        self._declared.clear()
        for lane in self._lanes.values():
            lane.executor.shutdown(wait=True)
        self._lanes.clear()
        with self._publishers_lock:
            self._undeclare(self._publishers.values())
            self._publishers.clear()
        try:
            self.teardown()
        finally:
            session, self._session = self._session, None
            if session is not None:
                session.close()

    def _undeclare(self, entities: Iterable[Any]) -> None:
        for entity in entities:
            try:
                entity.undeclare()
            except RuntimeError as exc:
                # The binding refuses ("Already borrowed") while another thread still holds
                # the entity, e.g. a handler replying as we stop (seen in CI); closing the
                # session undeclares it all the same.
                self.log.debug("undeclare deferred to session close: %s", exc)

    def run(self, stop: threading.Event | None = None) -> int:
        """Start, serve until SIGINT/SIGTERM (or ``stop`` is set), stop; return 0."""
        stop = stop or threading.Event()
        previous = {}
        if threading.current_thread() is threading.main_thread():
            previous = stop_on_signals(stop)
        try:
            self.start()
            try:
                stop.wait()
            finally:
                self.stop()
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)
        return 0

    def __enter__(self) -> Service:
        self.start()
        return self

    def __exit__(self, *_exc) -> None:
        self.stop()

    # -- answering --------------------------------------------------------------------------
    def _on_query(self, op: Operation, query: zenoh.Query) -> None:
        """On Zenoh's thread: hand the query to its lane, or refuse it at once."""
        received = time.time_ns()
        lane = self._lanes.get(op.lane)
        if lane is None or self.stopping:
            self._answer_now(op, query, received, ServiceUnavailableError(
                f"service {self.name} is stopping"))
        elif not lane.try_acquire():
            self._answer_now(op, query, received, OverloadedError(
                f"service {self.name} has {self.options.max_pending} queries waiting; retry"))
        else:
            try:
                lane.executor.submit(self._answer, op, query, received, lane)
            except RuntimeError:  # the executor shut down between the check and the submit
                lane.release()
                self._answer_now(op, query, received, ServiceUnavailableError(
                    f"service {self.name} is stopping"))

    def _answer_now(self, op: Operation, query: zenoh.Query, received: int,
                    error: ServiceError) -> None:
        try:
            raw = query.payload.to_bytes() if query.payload is not None else b""
            request = Request(str(query.key_expr), str(query.parameters), None, received)
            outcome = self._send_error(op, query, request, raw, error)
        finally:
            query.drop()
        self._publish_exchange(op, request, raw, outcome)

    def _answer(self, op: Operation, query: zenoh.Query, received: int, lane: _Lane) -> None:
        """On a worker thread: parse, validate, handle, reply; always drop the query.

        The exchange is published after the query is dropped: dropping it sends Zenoh's
        final message, which the caller waits for, so publishing first put the recording's
        cost (~0.3 ms, measured with the recorder on) into every caller's latency.
        """
        request, raw, outcome = None, b"", None
        try:
            raw = query.payload.to_bytes() if query.payload is not None else b""
            request = Request(str(query.key_expr), str(query.parameters), None, received, raw)
            if self.stopping:
                outcome = self._send_error(op, query, request, raw, ServiceUnavailableError(
                    f"service {self.name} is stopping"))
                return
            try:
                if len(raw) > self.options.max_request_bytes:
                    raise PayloadTooLargeError(
                        f"the payload has {len(raw)} bytes; {self.name} takes at most "
                        f"{self.options.max_request_bytes}")
                if op.parse:
                    request.body = messages.loads(raw)
                    request.parsed = bool(raw)
                reply_key = self._reply_key(op, request.key)
                if op.parse and op.request_schema is not None:
                    messages.validate(op.request_schema, request.body)
                reply = op.handler(request)
                if isinstance(reply, bytes):
                    payload = reply
                else:
                    if op.reply_schema is not None and self.options.validate_replies:
                        _check_reply(op, reply)
                    payload = _dump_reply(reply)
            except ServiceError as exc:
                outcome = self._send_error(op, query, request, raw, exc)
            except SensorimotorError as exc:
                outcome = self._send_error(op, query, request, raw,
                                           InvalidMessageError(str(exc)))
            except Exception as exc:  # a bug: answer, log the traceback, keep serving
                self.log.exception("%s %s failed on %s", self.name, op.name, request.key)
                outcome = self._send_error(op, query, request, raw, InternalServiceError(
                    f"{type(exc).__name__} in {self.name} {op.name}: {exc}"))
            else:
                try:
                    query.reply(reply_key, payload, encoding=JSON)
                except zenoh.ZError as exc:  # e.g. the caller gave up and the query expired
                    self.log.warning("could not reply to %s: %s", request.key, exc)
                self._count(ok=True)
                outcome = b'"reply":' + payload
        finally:
            query.drop()
            lane.release()
            if outcome is not None:
                self._publish_exchange(op, request, raw, outcome)

    def _reply_key(self, op: Operation, query_key: str) -> str:
        """Reply on the queryable's key when it is concrete, else on the query's key."""
        for key in (op.key, query_key):
            if not _is_pattern(key):
                return key
        raise InvalidMessageError(
            f"the key {query_key!r} is a pattern: name one concrete key for {op.name}",
            where="key")

    def _send_error(self, op: Operation, query: zenoh.Query, request: Request, raw: bytes,
                    error: ServiceError) -> bytes:
        """Send ``error`` as the reply; return the exchange's outcome for the recording."""
        payload = messages.dumps(error.to_body())
        try:
            query.reply_err(payload, encoding=JSON)
        except zenoh.ZError as exc:
            self.log.warning("could not send an error reply to %s: %s", request.key, exc)
        self._count(ok=False)
        return b'"error":' + payload

    def _count(self, *, ok: bool) -> None:
        with self._count_lock:
            self.answered += 1
            self.failed += not ok

    def _publish_exchange(self, op: Operation, request: Request, raw: bytes,
                          outcome: bytes) -> None:
        """Publish the exchange if anyone listens (schema ``exchange``); never raise."""
        try:
            publisher = self._publisher(self.keys.exchange(self.name, op.name))
            if not publisher.matching_status.matching:
                return
            replied = time.time_ns()
            head = messages.dumps({
                "service": self.name, "operation": op.name, "key": request.key,
                "parameters": request.parameters, "model": request.model,
                "request_time": messages.stamp(request.received_ns),
                "reply_time": messages.stamp(replied),
                "latency_ms": (replied - request.received_ns) / 1e6,
            })
            if len(raw) > self.options.max_request_bytes:
                body = messages.dumps(f"<{len(raw)} bytes, over the limit: not recorded>")
            else:
                body = raw if request.parsed else _as_json_text(raw)
            publisher.put(head[:-1] + b',"request":' + body + b"," + outcome + b"}",
                          encoding=JSON)
        except (zenoh.ZError, ServiceError, ValueError) as exc:
            self.log.warning("could not publish the %s exchange: %s", op.name, exc)

    def _publisher(self, key: str) -> zenoh.Publisher:
        with self._publishers_lock:
            publisher = self._publishers.get(key)
            if publisher is None:
                publisher = self.session.declare_publisher(
                    key, encoding=JSON, congestion_control=zenoh.CongestionControl.BLOCK,
                    reliability=zenoh.Reliability.RELIABLE)
                self._publishers[key] = publisher  # undeclared last, by _close
            return publisher

    def _deliver(self, lane: _Lane, callback: Callable[[str, Any], None], schema: str | None,
                 key: str, raw: bytes) -> None:
        try:
            document = messages.loads(raw)
            if schema is not None:
                messages.validate(schema, document)
            callback(key, document)
        except ServiceError as exc:
            self.log.warning("dropped a sample on %s: %s", key, exc)
        except Exception:  # a bug in the callback: log it, keep the subscription alive
            self.log.exception("subscriber callback failed on %s", key)
        finally:
            lane.release()


def worth_logging(count: int) -> bool:
    """Log a growing count at 1, 10, 100, then every 1000 (not at each one)."""
    return count in (1, 10, 100) or count % 1000 == 0


def stop_on_signals(stop: threading.Event,
                    signals: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM)) -> dict:
    """Make ``signals`` set ``stop``; return the handlers they had (for ``signal.signal``).

    The handler never takes ``stop``'s lock itself: a handler runs on the main thread
    between two bytecodes, and ``Event.set`` from there deadlocks when that thread is
    already inside ``stop.set()`` or ``stop.wait()`` holding the same lock (seen: ``up``
    hung for good after two SIGTERMs in quick succession, its stack Event.set -> handler ->
    Event.set). A short-lived thread sets it instead.
    """
    def handler(signum: int, frame: Any) -> None:
        if not stop.is_set():
            threading.Thread(target=stop.set, name="stop-signal", daemon=True).start()

    return {sig: signal.signal(sig, handler) for sig in signals}


def _is_pattern(key: str) -> bool:
    return "*" in key or "$" in key


def _check_reply(op: Operation, reply: Any) -> None:
    """A reply that breaks its schema is the service's bug, not the caller's."""
    try:
        messages.validate(op.reply_schema, reply)
    except InvalidMessageError as exc:
        raise InternalServiceError(f"the {op.name} reply breaks its schema: {exc}") from None


def _dump_reply(reply: Any) -> bytes:
    try:
        return messages.dumps(reply)
    except ValueError as exc:
        raise InvalidMessageError(
            "the answer is not finite (NaN or infinity): the request is far outside what the "
            "service can answer") from exc


def _as_json_text(raw: bytes) -> bytes:
    """A payload that was not JSON, for the exchange: null when empty, else a JSON string."""
    return messages.dumps(raw.decode("utf-8", "replace")) if raw else b"null"
