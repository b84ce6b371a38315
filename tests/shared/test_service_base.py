"""The Service base: structured errors, lanes, overload, exchanges, liveliness, shutdown."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import threading
import time
import uuid
from concurrent.futures import ThreadPoolExecutor

import pytest
import zenoh

from sensorimotor.errors import InvalidInputError
from sensorimotor.service import client, messages
from sensorimotor.service.base import (
    FAST,
    SLOW,
    Request,
    Service,
    ServiceOptions,
    stop_on_signals,
)
from sensorimotor.service.config import local_settings, open_session, router_settings
from sensorimotor.service.errors import (
    InternalServiceError,
    InvalidMessageError,
    NotFoundError,
    OverloadedError,
    PayloadTooLargeError,
    ServiceUnavailableError,
)


class Echo(Service):
    name = "echo"

    def __init__(self, settings, options=None):
        super().__init__(settings, options)
        self.release = threading.Event()
        self.entered = threading.Semaphore(0)

    def setup(self) -> None:
        ns = self.keys.namespace
        self.queryable(f"{ns}/echo/*", self.echo, operation="echo",
                       request_schema="completion-request")
        self.queryable(f"{ns}/fail/bug", self.bug, operation="bug")
        self.queryable(f"{ns}/fail/library", self.library, operation="library")
        self.queryable(f"{ns}/fail/missing", self.missing, operation="missing")
        self.queryable(f"{ns}/fail/reply", self.bad_reply, operation="bad-reply",
                       reply_schema="completion-reply")
        self.queryable(f"{ns}/block", self.block, operation="block", lane=SLOW)

    def echo(self, request: Request) -> dict:
        request.model = request.key.rsplit("/", 1)[1]
        return {"echo": request.body}

    def bug(self, request: Request):
        return {}["missing-key"]

    def library(self, request: Request):
        raise InvalidInputError("x must be positive")

    def missing(self, request: Request):
        raise NotFoundError("nothing here", where="model")

    def bad_reply(self, request: Request) -> dict:
        return {"x": "not a completion"}

    def block(self, request: Request) -> dict:
        self.entered.release()
        self.release.wait(10)
        return {"done": True}


def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


@contextlib.contextmanager
def running(make_service):
    """A router, a client session and ``make_service(settings)`` started on it."""
    endpoint, namespace = free_endpoint(), f"base-{uuid.uuid4().hex[:8]}"
    router = open_session(router_settings(endpoint))
    session = open_session(local_settings(endpoint, namespace))
    service = make_service(local_settings(endpoint, namespace))
    alive = client.AliveServices(session, service.keys)
    service.start()
    try:
        assert alive.wait_for([service.name], 10)
        yield service, session, alive
    finally:
        service.release.set()
        service.stop()
        alive.close()
        session.close()
        router.close()


@pytest.fixture()
def bus():
    with running(lambda settings: Echo(settings, ServiceOptions(lanes={FAST: 2, SLOW: 1},
                                                                max_pending=2))) as parts:
        yield parts


def test_replies_and_structured_errors(bus):
    service, session, _ = bus
    ns = service.keys.namespace
    assert client.query(session, f"{ns}/echo/m1", {"x": [1.0]}) == {"echo": {"x": [1.0]}}
    cases = [(f"{ns}/echo/m1", {"x": [True]}, InvalidMessageError, "x[0]"),
             (f"{ns}/echo/*", {"x": [1.0]}, InvalidMessageError, "key"),
             (f"{ns}/fail/bug", None, InternalServiceError, None),
             (f"{ns}/fail/library", None, InvalidMessageError, None),
             (f"{ns}/fail/missing", None, NotFoundError, "model"),
             (f"{ns}/fail/reply", None, InternalServiceError, None)]
    for key, body, error, where in cases:
        started = time.monotonic()
        with pytest.raises(error) as info:
            client.query(session, key, body, timeout=10)
        # answered with the error, not left to time out (that would be a 504 after 10 s)
        assert time.monotonic() - started < 5, "the query was not answered promptly"
        assert info.value.where == where, key
    # a malformed payload, then the service still answers
    with pytest.raises(InvalidMessageError, match="not valid JSON"):
        client.query(session, f"{ns}/echo/m1", payload=b"{")
    assert client.query(session, f"{ns}/echo/m2", {"x": [2.0]})["echo"] == {"x": [2.0]}
    assert service.answered >= 9 and service.failed >= 7


def test_a_full_lane_answers_overloaded_and_the_other_lane_keeps_going(bus):
    service, session, _ = bus
    key = f"{service.keys.namespace}/block"
    with ThreadPoolExecutor(4) as pool:
        # one query runs, two wait (max_pending=2 counts both), the fourth is refused
        futures = [pool.submit(client.query, session, key, None, timeout=20) for _ in range(2)]
        assert service.entered.acquire(timeout=10)
        deadline = time.monotonic() + 10
        while service.pending(SLOW) < 2:  # the second query reaches the lane
            assert time.monotonic() < deadline
            time.sleep(0.005)
        with pytest.raises(OverloadedError):
            client.query(session, key, timeout=10)
        # the fast lane is unaffected
        assert client.query(session, f"{service.keys.namespace}/echo/a", {"x": [1.0]})
        service.release.set()
        assert [f.result()["done"] for f in futures] == [True, True]


@contextlib.contextmanager
def published_exchanges(session, service):
    """The exchanges ``service`` publishes while inside: an event set at each, and the list."""
    got, seen = threading.Event(), []

    def keep(sample):
        seen.append(messages.loads(sample.payload.to_bytes()))
        got.set()

    subscriber = session.declare_subscriber(service.keys.exchange_any(), keep)
    try:
        yield got, seen
    finally:
        subscriber.undeclare()


def test_every_exchange_is_published_with_request_and_reply(bus):
    service, session, _ = bus
    with published_exchanges(session, service) as (got, seen):
        deadline = time.monotonic() + 10
        while not got.is_set() and time.monotonic() < deadline:
            client.query(session, f"{service.keys.namespace}/echo/model-a", {"x": [3.0]})
        assert got.wait(5)
    exchange = messages.validate("exchange", seen[0])
    assert exchange["service"] == "echo" and exchange["operation"] == "echo"
    assert exchange["model"] == "model-a" and exchange["request"] == {"x": [3.0]}
    assert exchange["reply"] == {"echo": {"x": [3.0]}}
    t0, t1 = exchange["request_time"], exchange["reply_time"]
    assert (t1["sec"], t1["nsec"]) >= (t0["sec"], t0["nsec"])


def test_stop_withdraws_liveliness_and_answers_what_is_in_flight(bus):
    service, session, alive = bus
    key = f"{service.keys.namespace}/block"
    with ThreadPoolExecutor(1) as pool:
        future = pool.submit(client.query, session, key, None, timeout=20)
        assert service.entered.acquire(timeout=10)
        stopper = threading.Thread(target=service.stop)
        stopper.start()
        assert alive.wait_for(["echo"], 10, alive=False)
        service.release.set()
        stopper.join(10)
        assert not stopper.is_alive()
        assert future.result(timeout=10) == {"done": True}
    with pytest.raises(ServiceUnavailableError):
        client.query(session, f"{service.keys.namespace}/echo/x", {"x": [1.0]}, timeout=2)


def test_the_exchange_of_a_query_answered_during_stop_is_still_published(bus):
    # The exchange publishers used to be undeclared before the lanes finished: the caller got
    # its reply, the recording lost the exchange.
    service, session, _ = bus
    key = f"{service.keys.namespace}/block"
    seen = []
    exchanges = threading.Semaphore(0)

    def keep(sample):
        seen.append(messages.loads(sample.payload.to_bytes())["operation"])
        exchanges.release()

    subscriber = session.declare_subscriber(service.keys.exchange_any(), keep)
    try:
        service.release.set()  # a first query declares the operation's exchange publisher
        assert client.query(session, key, None, timeout=10) == {"done": True}
        assert exchanges.acquire(timeout=10)
        service.release.clear()
        with ThreadPoolExecutor(1) as pool:
            future = pool.submit(client.query, session, key, None, timeout=20)
            assert service.entered.acquire(timeout=10)  # (the first query's entry)
            assert service.entered.acquire(timeout=10)
            stopper = threading.Thread(target=service.stop)
            stopper.start()
            service.release.set()
            assert future.result(timeout=10) == {"done": True}
            stopper.join(10)
        assert exchanges.acquire(timeout=10), "the in-flight query's exchange was lost"
    finally:
        subscriber.undeclare()
    assert seen == ["block", "block"]


@pytest.mark.timeout(30)
def test_a_signal_sets_stop_even_when_it_finds_stop_locked():
    """A handler runs on the main thread between two bytecodes, possibly while that thread
    holds the event's lock (inside stop.wait() or a first signal's stop.set()); setting the
    event from there deadlocked ``up`` once. Here the signal arrives with the lock held."""
    stop = threading.Event()
    previous = stop_on_signals(stop, (signal.SIGUSR1,))
    try:
        with stop._cond:  # CPython's Event keeps its lock in a Condition
            os.kill(os.getpid(), signal.SIGUSR1)  # handled right here, the lock still held
            for _ in range(100):  # let the handler run (a bytecode boundary; no waiting)
                pass
        assert stop.wait(5.0)
    finally:
        signal.signal(signal.SIGUSR1, previous[signal.SIGUSR1])


class Listener(Service):
    name = "listener"

    def __init__(self, settings, options=None):
        super().__init__(settings, options)
        self.release = threading.Event()
        self.got: list[int] = []
        self.first: int | None = None  # the first sample the callback saw
        self.all_in = threading.Event()

    def setup(self) -> None:
        self.subscribe(f"{self.keys.namespace}/in", self.on_sample)

    def on_sample(self, key: str, document) -> None:
        if self.first is None:
            self.first = document["i"]
        self.release.wait(10)
        self.got.append(document["i"])
        if document["i"] == -1:
            self.all_in.set()


def test_a_lagging_subscription_drops_beyond_its_bound_and_then_catches_up():
    with running(lambda settings: Listener(settings, ServiceOptions(max_pending=3))) as (
            service, session, _):
        key = f"{service.keys.namespace}/in"
        # BLOCK: only the subscription may drop samples here, not Zenoh's queues
        publisher = session.declare_publisher(
            key, congestion_control=zenoh.CongestionControl.BLOCK)
        deadline = time.monotonic() + 10
        i = 0
        while service.dropped(key) < 5:  # the callback is blocked: 3 are held, the rest drop
            assert time.monotonic() < deadline, "no sample was dropped"
            publisher.put(messages.dumps({"i": i}))
            i += 1
            time.sleep(0.002)  # pace the publisher, not a synchronisation
        # samples before the first were put before the route existed; wait for the ones
        # still in flight: all but the three held must be dropped before the callback runs
        # (whose first call may not have begun yet on a busy machine: first is then None)
        while service.first is None or service.dropped(key) < i - service.first - 3:
            assert time.monotonic() < deadline, "samples were neither held nor dropped"
            time.sleep(0.005)
        first = service.first
        # every later one dropped, counted now: after the release the first -1 may still
        # find the three held samples in the lane (their worker not yet woken) and drop too
        assert service.dropped(key) == i - first - 3
        service.release.set()
        while not service.all_in.is_set():  # once it caught up, samples get through again
            assert time.monotonic() < deadline, "the subscription did not recover"
            publisher.put(messages.dumps({"i": -1}))
            service.all_in.wait(0.05)
        assert service.got[:3] == [first, first + 1, first + 2]  # three held, in order
        assert len(service.got) - service.got.count(-1) == 3


def test_the_options_bound_the_payload_and_may_skip_reply_validation():
    """max_request_bytes is the largest payload taken (one byte more is payload_too_large,
    recorded without its body); validate_replies=False lets a reply through unchecked."""
    limit = 64
    with running(lambda settings: Echo(settings, ServiceOptions(
            max_request_bytes=limit, validate_replies=False))) as (service, session, _):
        ns = service.keys.namespace
        at_limit = b'{"x": [1.0]' + b" " * (limit - 12) + b"}"
        assert len(at_limit) == limit
        with published_exchanges(session, service) as (got, seen):
            deadline = time.monotonic() + 10
            while not got.is_set():  # until the service sees the subscriber
                assert time.monotonic() < deadline, "no exchange was published"
                client.query(session, f"{ns}/echo/warm-up", {"x": [0.0]})
                got.wait(0.05)
            assert client.query(session, f"{ns}/echo/at-limit", payload=at_limit) == {
                "echo": {"x": [1.0]}}
            with pytest.raises(PayloadTooLargeError, match=f"takes at most {limit}"):
                client.query(session, f"{ns}/echo/over-limit", payload=at_limit + b" ")
            # not a completion reply, and yet sent: the reply schema is not checked
            assert client.query(session, f"{ns}/fail/reply") == {"x": "not a completion"}
            deadline = time.monotonic() + 10
            while not {"at-limit", "over-limit", "reply"} <= {
                    e["key"].rsplit("/", 1)[1] for e in list(seen)}:
                assert time.monotonic() < deadline, "the exchanges did not arrive"
                got.clear()
                got.wait(0.05)
    exchanges = {e["key"].rsplit("/", 1)[1]: e for e in seen}
    assert exchanges["at-limit"]["request"] == {"x": [1.0]}
    over = exchanges["over-limit"]
    assert over["request"] == f"<{limit + 1} bytes, over the limit: not recorded>"
    assert over["error"]["error"]["code"] == "payload_too_large"


def test_a_query_still_queued_when_stop_begins_is_refused_as_stopping(bus):
    """Stopping finishes the queries running, and refuses the queued ones (they would
    start work the service is giving up)."""
    service, session, _ = bus
    key = f"{service.keys.namespace}/block"
    with ThreadPoolExecutor(2) as pool:
        running_query = pool.submit(client.query, session, key, None, timeout=20)
        assert service.entered.acquire(timeout=10)
        queued = pool.submit(client.query, session, key, None, timeout=20)
        deadline = time.monotonic() + 10
        while service.pending(SLOW) < 2:  # the second query waits in the one-thread lane
            assert time.monotonic() < deadline
            time.sleep(0.005)
        stopper = threading.Thread(target=service.stop)
        stopper.start()
        assert service._stopping.wait(10)
        service.release.set()
        assert running_query.result(timeout=10) == {"done": True}
        with pytest.raises(ServiceUnavailableError, match="echo is stopping"):
            queued.result(timeout=10)
        stopper.join(10)
        assert not stopper.is_alive()


class Stalling(Echo):
    """An Echo whose interrupt() holds the stop until told, and that counts its teardowns."""

    def __init__(self, settings, options=None):
        super().__init__(settings, options)
        self.interrupted, self.go_on = threading.Event(), threading.Event()
        self.teardowns = 0

    def interrupt(self) -> None:
        self.interrupted.set()
        self.go_on.wait(10)

    def teardown(self) -> None:
        self.teardowns += 1


def test_a_query_arriving_while_stopping_is_refused_at_once_and_stop_twice_is_harmless():
    with running(Stalling) as (service, session, alive):
        key = f"{service.keys.namespace}/block"
        with ThreadPoolExecutor(1) as pool:
            first = pool.submit(client.query, session, key, None, timeout=20)
            assert service.entered.acquire(timeout=10)  # it holds the slow lane's one thread
            stopper = threading.Thread(target=service.stop)
            stopper.start()
            assert service.interrupted.wait(10)  # stopping: the queryables are still declared
            assert alive.wait_for(["echo"], 10, alive=False)
            started = time.monotonic()
            with pytest.raises(ServiceUnavailableError, match="echo is stopping"):
                client.query(session, key, timeout=10)
            assert time.monotonic() - started < 5  # refused at once, not queued behind the first
            service.release.set()
            service.go_on.set()
            assert first.result(timeout=10) == {"done": True}
        stopper.join(10)
        assert not stopper.is_alive() and service.teardowns == 1
        service.stop()  # a second stop does nothing
        assert service.teardowns == 1


class Misdeclared(Service):
    """Declares one queryable, then one on a lane that does not exist."""

    name = "misdeclared"

    def __init__(self, settings, options=None):
        super().__init__(settings, options)
        self.teardowns = 0

    def setup(self) -> None:
        self.queryable(f"{self.keys.namespace}/fine", lambda request: {}, operation="fine")
        self.queryable(f"{self.keys.namespace}/bulk", lambda request: {}, operation="bulk",
                       lane="bulk")

    def teardown(self) -> None:
        self.teardowns += 1


def test_a_start_that_fails_in_setup_undoes_what_it_declared():
    endpoint, namespace = free_endpoint(), f"base-{uuid.uuid4().hex[:8]}"
    router = open_session(router_settings(endpoint))
    session = open_session(local_settings(endpoint, namespace))
    service = Misdeclared(local_settings(endpoint, namespace))
    try:
        with pytest.raises(ValueError, match="no lane 'bulk'; the lanes are"):
            service.start()
        assert service.teardowns == 1
        # the queryable declared before the failure went with the session: nothing answers
        with pytest.raises(ServiceUnavailableError, match="no service answers"):
            client.query(session, f"{namespace}/fine", timeout=5)
        service.stop()  # nothing to stop
        assert service.teardowns == 1
    finally:
        service.stop()
        session.close()
        router.close()


def test_a_service_needs_a_name_and_publish_checks_the_schema_first():
    class Nameless(Service):
        pass

    with pytest.raises(TypeError, match="must set the class attribute 'name'"):
        Nameless(local_settings())
    service = Echo(local_settings())  # not started: a valid document would need the session
    with pytest.raises(InvalidMessageError):
        service.publish("ns/out", {"not": "an exchange"}, schema="exchange")
    with pytest.raises(ServiceUnavailableError, match="not started"):
        service.publish("ns/out", {"any": "document"})
