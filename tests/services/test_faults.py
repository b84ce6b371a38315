"""Faults survived: the PSOM server, the recorder and the router killed under load, and
services whose handlers raise or block.

Load is bounded in count and time: a few threads send completions back to back while
a fault is injected. Every request is timed; none may hang.
"""

from __future__ import annotations

import json
import signal
import threading
import time
from dataclasses import dataclass, field

import httpx
import pytest
import zenoh

from sensorimotor.recording import open_recording
from sensorimotor.recording.recovery import recover
from sensorimotor.service import client
from sensorimotor.service.base import Request, Service
from sensorimotor.service.config import local_settings
from sensorimotor.service.errors import InternalServiceError
from sensorimotor.service.keys import ARM_SIM_SERVICE
from tests.services.conftest import wait_health, wait_until

QUERY = {"given": {"x": 0.6579, "y": -0.0197, "z": -0.0314}}
GATEWAY_TIMEOUT = 1.0
HANG = 5.0
"""No request may take longer than this (the gateway's timeout is 1 s here)."""
NOTICED = 3.0
"""The gateway notices a killed or restarted PSOM server within this (typically some 10 ms;
with the liveliness token broken it would take Zenoh's 10 s lease, or never)."""


@dataclass
class Load:
    """``threads`` clients posting completions until stopped (at most ``limit`` s / requests)."""

    url: str
    threads: int = 3
    limit_s: float = 60.0
    limit_requests: int = 20_000
    results: list[tuple[float, float, int]] = field(default_factory=list)  # start, end, status
    _stop: threading.Event = field(default_factory=threading.Event)
    _workers: list[threading.Thread] = field(default_factory=list)
    _lock: threading.Condition = field(default_factory=threading.Condition)  # notified per result

    def __enter__(self) -> Load:
        deadline = time.monotonic() + self.limit_s
        for _ in range(self.threads):
            worker = threading.Thread(target=self._run, args=(deadline,), daemon=True)
            worker.start()
            self._workers.append(worker)
        return self

    def _run(self, deadline: float) -> None:
        with httpx.Client(base_url=self.url, timeout=30.0) as http:
            while not self._stop.is_set() and time.monotonic() < deadline:
                with self._lock:
                    if len(self.results) >= self.limit_requests:
                        return
                started = time.monotonic()
                try:
                    status = http.post("/v1/models/puma-ik/complete", json=QUERY).status_code
                except httpx.HTTPError:
                    status = 0
                with self._lock:
                    self.results.append((started, time.monotonic(), status))
                    self._lock.notify_all()

    def wait_for(self, predicate, timeout: float) -> bool:
        """Until ``predicate(results)`` holds (checked as each result comes in)."""
        with self._lock:
            return self._lock.wait_for(lambda: predicate(self.results), timeout)

    def __exit__(self, *_exc) -> None:
        self._stop.set()
        for worker in self._workers:
            worker.join(HANG + 30)
        assert not any(w.is_alive() for w in self._workers), "a load thread hangs"

    def since(self, t: float) -> list[tuple[float, float, int]]:
        with self._lock:
            return [r for r in self.results if r[0] >= t]


@pytest.fixture()
def killable(tmp_path, new_system):
    system = new_system(tmp_path, {"gateway": {"SENSORIMOTOR_GATEWAY_TIMEOUT_S":
                                               str(GATEWAY_TIMEOUT)}})
    try:
        system.start_router()
        system.start_psom()
        system.start_gateway()
        yield system
    finally:
        for name in [n for n in system.processes if n not in ("router", "psom", "gateway")]:
            system.stop(name, signal.SIGKILL)
        system.close()


def test_psom_server_killed_under_load_gives_503_promptly_and_recovers(killable):
    """The README's figures (503 within 1 s of the kill, served again at once) are printed,
    not asserted: wall-clock bounds here only separate the liveliness path (milliseconds)
    from what would replace it if it broke, Zenoh's 10 s lease and the 1 s query timeout."""
    system = killable
    with Load(system.url) as load, httpx.Client(base_url=system.url, timeout=30) as http:
        assert load.wait_for(lambda r: sum(s == 200 for *_, s in r) >= 30, 60)
        killed = time.monotonic()
        system.processes.pop("psom").send_signal(signal.SIGKILL)
        assert load.wait_for(lambda r: any(s == 503 and a >= killed for a, _, s in r),
                             NOTICED)
        first_503 = min(b for a, b, s in load.since(killed) if s == 503)
        # from NOTICED s after the kill on, every answer is 503, and quickly
        assert load.wait_for(lambda r: sum(a >= killed + NOTICED for a, _, _ in r) >= 30, 30)
        late = load.since(killed + NOTICED)
        health = http.get("/healthz")
        assert health.status_code == 503 and health.json()["services"]["psom"] is False
        spawned = time.monotonic()
        system.start_psom()  # returns once its liveliness token is seen
        alive = time.monotonic()
        assert load.wait_for(lambda r: any(s == 200 and a >= alive for a, _, s in r), 10)
        back = min(b for a, b, s in load.since(alive) if s == 200)
    results = load.results
    assert first_503 - killed <= NOTICED, f"first 503 {first_503 - killed:.3f} s after the kill"
    assert late and {s for a, _, s in late if a < spawned} == {503}
    # refused on the token, not after a query that waited for the gateway's timeout
    assert max(b - a for a, b, s in late if a < spawned) < GATEWAY_TIMEOUT
    assert max(b - a for a, b, _ in results) < HANG, "a request hung"
    assert {s for *_, s in results} <= {200, 503, 504}, "only served, unavailable or timeout"
    assert back - alive <= NOTICED, f"served again {back - alive:.3f} s after the server was back"
    assert system.processes["gateway"].poll() is None  # never restarted
    print(f"\nfaults: PSOM SIGKILL -> first 503 after {first_503 - killed:.3f} s; "
          f"restart (token) -> first 200 after {back - alive:.3f} s "
          f"(process start {alive - spawned:.1f} s); {len(results)} requests, longest "
          f"{max(b - a for a, b, _ in results):.3f} s")


def _publisher(system, topic: str, rate_hz: float, stop: threading.Event,
               sent: list[tuple[int, float]], limit: int = 50_000) -> threading.Thread:
    """Publish ``{"i": n}`` on ``topic`` at ``rate_hz`` until ``stop``; ``sent`` gets (n, when)."""
    def run() -> None:
        # BLOCK: the default (DROP) loses samples when a queue is full, e.g. the router's to
        # the recorder (at nice 10) on a busy machine, which the test would count as lost
        # by the recorder
        publisher = system.session.declare_publisher(
            topic, congestion_control=zenoh.CongestionControl.BLOCK,
            reliability=zenoh.Reliability.RELIABLE)
        try:
            period, due = 1.0 / rate_hz, time.monotonic()
            for i in range(limit):
                if stop.is_set():
                    return
                publisher.put(json.dumps({"i": i}).encode())
                sent.append((i, time.monotonic()))
                due += period
                delay = due - time.monotonic()
                if delay > 0:
                    stop.wait(delay)  # pacing at the fixed rate
        finally:
            publisher.undeclare()
    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread


def _recorded(path, topic: str) -> set[int]:
    return {json.loads(m.data)["i"] for m in open_recording(path).messages if m.topic == topic}


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM], ids=["SIGKILL", "SIGTERM"])
def test_recorder_killed_under_load_keeps_everything_older_than_1s(killable, tools, tmp_path,
                                                                  sig):
    system = killable
    path = tmp_path / f"faults-{sig.name}.mcap"
    recorder = tools.spawn("serve", "recorder", str(path), *system.common())
    system.processes["recorder"] = recorder
    system.wait_alive("recorder", recorder)
    topic = f"{system.namespace}/faults/load"
    stop, sent = threading.Event(), []
    with Load(system.url, threads=2) as load:
        publisher = _publisher(system, topic, 500.0, stop, sent)
        assert load.wait_for(lambda r: len(r) >= 50 and len(sent) >= 1000, 60)
        signalled, signalled_ns = time.monotonic(), time.time_ns()
        recorder.send_signal(sig)
        code = recorder.wait(30)
        stop.set()
        publisher.join(10)
    system.processes.pop("recorder")
    got = _recorded(path, topic)
    old = [i for i, t in sent if t < signalled - 1.0]
    missing = sorted(set(old) - got)
    assert not missing, f"{len(missing)} of {len(old)} messages older than 1 s lost"
    recording = open_recording(path)
    if sig == signal.SIGTERM:
        assert code == 0 and recording.complete, recording.problems
        before = [i for i, t in sent if t < signalled]
        assert set(before) <= got, "SIGTERM: a message sent before the signal is missing"
    else:
        assert code == -signal.SIGKILL and not recording.complete
        report = recover(path)
        assert report.messages >= len(old)
        assert set(before_recovery := old) <= _recorded(report.output, topic)
        assert before_recovery
    # the gateway's exchanges came along: every HTTP exchange logged more than 1.5 s before
    # the signal has its Zenoh exchange, by id (younger ones may have lost their pair to the
    # signal: the PSOM server publishes its exchange after its reply, so it can come later)
    http = [json.loads(m.data) for m in recording.messages if m.topic.endswith("/gateway/http")
            and m.log_time < signalled_ns - 1_500_000_000]
    zenoh_ids = {json.loads(m.data).get("parameters", "")
                 for m in recording.messages if m.topic.endswith("/exchange/psom/complete")}
    unpaired = [h["request_id"] for h in http
                if f"origin=gateway;request={h['request_id']}" not in zenoh_ids]
    assert http and not unpaired, f"{len(unpaired)} of {len(http)} HTTP exchanges unpaired"
    print(f"\nfaults: recorder {sig.name} after {len(sent)} samples: "
          f"{len(got)} recorded, {len(old)} older than 1 s all kept")


def test_router_killed_and_restarted_services_reconnect_by_themselves(killable, tools):
    system = killable
    with httpx.Client(base_url=system.url, timeout=30) as http:
        assert http.post("/v1/models/puma-ik/complete", json=QUERY).status_code == 200
        router = system.processes.pop("router")
        router.send_signal(signal.SIGKILL)
        router.wait(10)
        restarted = tools.spawn("serve", "router", "--listen", system.endpoint,
                                "--log-level", "WARNING")
        system.processes["router"] = restarted
        # a new service reachable only through the new router must be found by the gateway
        system.stop("psom", signal.SIGKILL)
        wait_health(http, 503)  # the gateway saw the PSOM server go
        started = time.monotonic()
        system.start_psom()
        # the test's own session sees the new server first; the gateway's, reconnecting to
        # the new router by itself, only shows it in its answers
        wait_until(lambda: http.post("/v1/models/puma-ik/complete", json=QUERY).status_code
                   == 200, 30, "services reconnected to the new router")
        print(f"\nfaults: router restarted; a new PSOM server served through the gateway "
              f"{time.monotonic() - started:.1f} s after it was started")
    assert system.processes["gateway"].poll() is None


# -- handlers that raise or block -------------------------------------------------------------
class Misbehaving(Service):
    """Stands in for the arm simulator: one arm's handler raises, another's blocks."""

    name = ARM_SIM_SERVICE

    def __init__(self, settings) -> None:
        super().__init__(settings)
        self.release = threading.Event()
        self.blocked = threading.Semaphore(0)

    def setup(self) -> None:
        self.queryable(self.keys.arm_any("info"), self.info, operation="info")
        self.queryable(self.keys.arms(), self.arms, operation="arms")

    def arms(self, request: Request) -> dict:
        return {"arms": []}

    def info(self, request: Request) -> dict:
        arm = self.keys.arm_of_key(request.key)
        if arm == "raising":
            raise RuntimeError("a bug in the handler")
        if arm == "blocking":
            self.blocked.release()
            self.release.wait(30)
        return {"name": arm}


def test_a_raising_or_blocking_service_leaves_the_others_going(killable):
    system = killable
    service = Misbehaving(local_settings(system.endpoint, system.namespace))
    service.start()
    try:
        assert system.alive.wait_for([ARM_SIM_SERVICE], 30)
        with httpx.Client(base_url=system.url, timeout=30) as http:
            wait_until(lambda: http.get("/v1/arms/raising").status_code != 503, 30,
                       "the gateway saw the service's token")
            raised = http.get("/v1/arms/raising")
            assert raised.status_code == 500 and raised.json()["error"]["code"] == \
                "internal_error"
            assert "Traceback" not in raised.text
            results: dict[str, tuple[int, float]] = {}

            def timed(name: str, call) -> None:
                started = time.monotonic()
                results[name] = (call().status_code, time.monotonic() - started)

            threads = [threading.Thread(target=timed, args=(
                f"blocked-{i}", lambda: http.get("/v1/arms/blocking"))) for i in range(3)]
            for thread in threads:
                thread.start()
            assert service.blocked.acquire(timeout=10)
            # while those hang in the service, the PSOM server and the same service answer
            for i in range(20):
                timed(f"psom-{i}", lambda: http.post("/v1/models/puma-ik/complete", json=QUERY))
            timed("arms", lambda: http.get("/v1/arms"))
            for thread in threads:
                thread.join(HANG + 5)
        blocked = [results[f"blocked-{i}"] for i in range(3)]
        assert all(status == 504 for status, _ in blocked), blocked
        assert all(GATEWAY_TIMEOUT * 0.9 <= took < HANG for _, took in blocked), blocked
        # 200 means answered within the gateway's 1 s timeout (else 504); the wall clock
        # only guards against a hang
        assert all(results[f"psom-{i}"][0] == 200 for i in range(20))
        assert max(results[f"psom-{i}"][1] for i in range(20)) < HANG
        assert results["arms"][0] == 200
        with pytest.raises(InternalServiceError) as raised:  # over Zenoh too: a 500
            client.query(system.session, system.keys.arm_op("raising", "info"), timeout=5)
        assert raised.value.status == 500 and raised.value.code == "internal_error"
    finally:
        service.release.set()
        service.stop()
