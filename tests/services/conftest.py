"""Real services for the tests: separate processes, real Zenoh on loopback, real uvicorn.

Each test run uses its own ports (picked free) and its own namespace, so that runs
never see each other. Waits are on events with timeouts: liveliness tokens
(:class:`AliveServices`), or a line a process prints.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import pytest

from sensorimotor.service.client import AliveServices
from sensorimotor.service.config import ZenohSettings, open_session
from sensorimotor.service.keys import Keys

START_TIMEOUT = 60.0


_PORTS_GIVEN: set[int] = set()


def free_port() -> int:
    """A loopback port free now and not given out before in this run: the port is closed
    again before a child binds it, so two calls in a row could otherwise get the same one."""
    while True:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        if port not in _PORTS_GIVEN:
            _PORTS_GIVEN.add(port)
            return port


def wait_for_port(port: int, process: subprocess.Popen, timeout: float = START_TIMEOUT) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert process.poll() is None, f"process exited with {process.returncode}"
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                return
        except OSError:
            time.sleep(0.02)
    raise TimeoutError(f"nothing listens on port {port} after {timeout} s")


def wait_until(predicate, timeout: float, what: str, interval: float = 0.05) -> None:
    """Poll ``predicate`` until it holds; fail the test after ``timeout`` s. Only for what
    gives the test no event (a gateway's view of liveliness, a process's /proc entry)."""
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, f"{what} within {timeout} s"
        time.sleep(interval)


def wait_health(http: httpx.Client, status: int, timeout: float = 30.0) -> None:
    """Until the gateway's ``/healthz`` answers ``status``: the gateway learns of a
    service's liveliness asynchronously, and only its answers tell the test."""
    wait_until(lambda: http.get("/healthz").status_code == status, timeout,
               f"/healthz answered {status}", interval=0.02)


def spawn(*argv: str, env: dict[str, str] | None = None, **kwargs) -> subprocess.Popen:
    """``sensorimotor ARGV...`` as a child process (same interpreter)."""
    return subprocess.Popen([sys.executable, "-m", "sensorimotor_services.cli.main", *argv],
                            env={**os.environ, **(env or {})}, **kwargs)


def run_cli(*argv: str, timeout: float = 300.0) -> subprocess.CompletedProcess:
    """``sensorimotor ARGV...`` run to its end (same interpreter), its output captured."""
    return subprocess.run([sys.executable, "-m", "sensorimotor_services.cli.main", *argv],
                          capture_output=True, text=True, timeout=timeout)


def stop(process: subprocess.Popen, sig: int = signal.SIGTERM, timeout: float = 15.0) -> int:
    if process.poll() is None:
        process.send_signal(sig)
    try:
        return process.wait(timeout)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()
        raise AssertionError(f"process {process.pid} did not stop within {timeout} s") from None


@dataclass
class System:
    """A router, a PSOM server and a gateway, started for a group of tests."""

    namespace: str
    endpoint: str
    http_port: int
    models_dir: Path
    processes: dict[str, subprocess.Popen] = field(default_factory=dict)
    env: dict[str, dict[str, str]] = field(default_factory=dict)
    session: object = None
    alive: AliveServices | None = None

    @property
    def keys(self) -> Keys:
        return Keys(self.namespace)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.http_port}"

    def common(self) -> list[str]:
        return ["--connect", self.endpoint, "--namespace", self.namespace,
                "--log-level", "WARNING"]

    def start_router(self) -> None:
        router = spawn("serve", "router", "--listen", self.endpoint, "--log-level", "WARNING")
        self.processes["router"] = router
        wait_for_port(int(self.endpoint.rsplit(":", 1)[1]), router)
        self.session = open_session(ZenohSettings(mode="client", connect=(self.endpoint,),
                                                  namespace=self.namespace))
        self.alive = AliveServices(self.session, self.keys)

    def start_psom(self, *extra: str) -> subprocess.Popen:
        process = spawn("serve", "psom", "--models-dir", str(self.models_dir), *self.common(),
                        *extra, env=self.env.get("psom"))
        self.processes["psom"] = process
        self.wait_alive("psom", process)
        return process

    def start_gateway(self) -> subprocess.Popen:
        process = spawn("serve", "gateway", "--port", str(self.http_port), *self.common(),
                        env=self.env.get("gateway"))
        self.processes["gateway"] = process
        self.wait_alive("gateway", process)
        return process

    def wait_alive(self, name: str, process: subprocess.Popen, alive: bool = True) -> None:
        deadline = time.monotonic() + START_TIMEOUT
        while not self.alive.wait_for([name], 0.2, alive=alive):
            assert not alive or process.poll() is None, f"{name} exited: {process.returncode}"
            assert time.monotonic() < deadline, f"{name} did not become alive={alive}"

    def stop(self, name: str, sig: int = signal.SIGTERM) -> int:
        return stop(self.processes.pop(name), sig)

    def close(self) -> None:
        codes = {}
        for name in [n for n in ("gateway", "psom") if n in self.processes]:
            codes[name] = self.stop(name)
        if self.alive is not None:
            self.alive.close()
        if self.session is not None:
            self.session.close()
        if "router" in self.processes:
            codes["router"] = self.stop("router")
        assert all(code == 0 for code in codes.values()), f"exit codes {codes}"


def make_system(tmp: Path, env: dict[str, dict[str, str]] | None = None) -> System:
    return System(namespace=f"smtest-{uuid.uuid4().hex[:8]}",
                  endpoint=f"tcp/127.0.0.1:{free_port()}", http_port=free_port(),
                  models_dir=tmp / "models", env=env or {})


# Small limits, so that the limit tests send small bodies.
GATEWAY_ENV = {"SENSORIMOTOR_GATEWAY_MAX_BODY_BYTES": str(64 * 1024),
               "SENSORIMOTOR_GATEWAY_MAX_BATCH_BODY_BYTES": str(256 * 1024),
               "SENSORIMOTOR_GATEWAY_MAX_MODEL_BODY_BYTES": str(1024 * 1024)}
PSOM_ENV = {"SENSORIMOTOR_PSOM_MAX_NODES": "1000"}


@pytest.fixture(scope="session")
def system(tmp_path_factory) -> Iterator[System]:
    """The system most tests share (do not stop its services in a test)."""
    sys_ = make_system(tmp_path_factory.mktemp("system"),
                       {"gateway": GATEWAY_ENV, "psom": PSOM_ENV})
    try:
        sys_.start_router()
        sys_.start_psom()
        sys_.start_gateway()
        yield sys_
    finally:
        sys_.close()


@pytest.fixture(scope="session")
def http(system: System) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=system.url, timeout=30.0) as client:
        yield client


@pytest.fixture(scope="session")
def new_system():
    """``new_system(tmp, env)``: a System of its own, for tests that stop its services."""
    return make_system


@dataclass(frozen=True)
class Tools:
    free_port = staticmethod(free_port)
    spawn = staticmethod(spawn)
    stop = staticmethod(stop)
    wait_for_port = staticmethod(wait_for_port)


@pytest.fixture(scope="session")
def tools() -> Tools:
    """Helpers for tests that run processes of their own: free_port, spawn, stop,
    wait_for_port."""
    return Tools()
