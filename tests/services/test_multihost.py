"""Services on separate hosts, connected only through a Zenoh router.

The hosts are network namespaces made by the test (:mod:`hosts`): a hub runs the
router; the PSOM server and the gateway each run on a host of their own whose only
link goes to the hub, so every query crosses the router. Cutting the PSOM host's
link makes the gateway answer 503 once the Zenoh lease expires (2 s here; 504 for a
query caught in between, never a hang), and it serves again once the link is back,
without any restart.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import time
import uuid

import hosts as hostlib  # tests/services/hosts.py
import httpx
import pytest

LEASE_MS = 2000
GATEWAY_TIMEOUT = 1.0
PORT = 8000
QUERY = {"given": {"x": 0.6579, "y": -0.0197, "z": -0.0314}}
ZENOH_CONFIG = {
    "transport": {"link": {"tx": {"lease": LEASE_MS, "keep_alive": 4}}},
    "connect": {"retry": {"period_init_ms": 200, "period_max_ms": 1000,
                          "period_increase_factor": 2}},
}

pytestmark = pytest.mark.skipif(not hostlib.available(),
                                reason="network namespaces need root and 'ip netns'")


@pytest.fixture(scope="module")
def spread(tmp_path_factory):
    """Router on the hub, the PSOM server and the gateway on hosts of their own."""
    tmp = tmp_path_factory.mktemp("multihost")
    config = tmp / "zenoh.json5"
    config.write_text(json.dumps(ZENOH_CONFIG))
    namespace = f"smhost-{uuid.uuid4().hex[:6]}"
    common = ["--namespace", namespace, "--zenoh-config", str(config), "--log-level", "WARNING"]
    processes: dict[str, subprocess.Popen] = {}
    with hostlib.Hosts(("psom", "gateway")) as net:
        try:
            processes["router"] = net.popen("hub", ["serve", "router", "--listen",
                                                    "tcp/0.0.0.0:7447", *common])
            router_for = {h: f"tcp/{net.address(h, hub_side=True)}:7447"
                          for h in ("psom", "gateway")}
            # A client session that finds no router at start exits (with a clear error):
            # start the services only once the router listens (seen racing in CI).
            _wait_listening(net, "psom", net.address("psom", hub_side=True), 7447,
                            processes["router"])
            processes["psom"] = net.popen("psom", [
                "serve", "psom", "--connect", router_for["psom"], "--models-dir",
                str(tmp / "models"), *common])
            processes["gateway"] = net.popen("gateway", [
                "serve", "gateway", "--connect", router_for["gateway"], "--port", str(PORT),
                *common], env={**os.environ,
                               "SENSORIMOTOR_GATEWAY_TIMEOUT_S": str(GATEWAY_TIMEOUT)})
            http = _Client(net)
            http.wait_status("/healthz", 200, 120, processes)
            yield net, http, processes
        finally:
            for name in ("gateway", "psom", "router"):
                if name in processes:
                    hostlib.stop(processes[name])
            if "http" in locals():
                http.close()


def _wait_listening(net: hostlib.Hosts, host: str, address: str, port: int,
                    router: subprocess.Popen, timeout: float = 30.0) -> None:
    """Until ``address:port`` accepts a TCP connection from inside ``host``."""
    def connects() -> bool:
        try:
            socket.create_connection((address, port), timeout=0.5).close()
            return True
        except OSError:
            return False
    deadline = time.monotonic() + timeout
    while not net.run_in(host, connects):
        assert router.poll() is None, f"router exited with {router.returncode}"
        assert time.monotonic() < deadline, f"router never listened on {address}:{port}"
        time.sleep(0.05)


class _Client:
    """HTTP to the gateway from inside the gateway's host."""

    def __init__(self, net: hostlib.Hosts) -> None:
        self.net = net
        self.http = net.run_in("gateway", httpx.Client, base_url=f"http://127.0.0.1:{PORT}",
                               timeout=30.0)

    def request(self, method: str, path: str, **kwargs) -> tuple[int, float, dict]:
        def call():
            started = time.monotonic()
            response = self.http.request(method, path, **kwargs)
            return response.status_code, time.monotonic() - started, response.json()
        return self.net.run_in("gateway", call)

    def complete(self) -> tuple[int, float, dict]:
        return self.request("POST", "/v1/models/puma-ik/complete", json=QUERY)

    def wait_status(self, path: str, status: int, timeout: float, processes=None) -> float:
        """Seconds until ``path`` answers ``status``."""
        started = time.monotonic()
        while True:
            try:
                if self.request("GET", path)[0] == status:
                    return time.monotonic() - started
            except httpx.HTTPError:
                pass
            for name, process in (processes or {}).items():
                assert process.poll() is None, f"{name} exited with {process.returncode}"
            assert time.monotonic() - started < timeout, f"{path} never answered {status}"
            time.sleep(0.05)

    def close(self) -> None:
        self.net.run_in("gateway", self.http.close)


def test_a_completion_crosses_the_router_between_hosts(spread):
    net, http, _ = spread
    status, _, reply = http.complete()
    assert status == 200 and len(reply["x"]) == 15
    assert reply["x"][6:9] == pytest.approx([0.6579, -0.0197, -0.0314], abs=0.02)
    # the two hosts share no link: the only way between them is the router
    probe = ["ip", "netns", "exec", net.ns("psom"), "ping", "-c1", "-W1",
             net.address("gateway")]
    assert subprocess.run(probe, capture_output=True).returncode != 0


def test_cutting_the_psom_hosts_link_degrades_to_503_and_the_link_returning_recovers(spread):
    net, http, processes = spread
    assert http.complete()[0] == 200
    answers: list[tuple[float, int, float]] = []  # seconds after the cut, status, took
    cut = time.monotonic()
    net.set_link("psom", up=False)
    try:
        while True:  # until the gateway knows (lease) and answers 503 at once
            status, took, _ = http.complete()
            answers.append((time.monotonic() - cut, status, took))
            if status == 503 and took < 0.5:
                break
            assert time.monotonic() - cut < LEASE_MS / 1000 + 10, answers[-5:]
        degraded = answers[-1][0]
        health = http.request("GET", "/healthz")
        assert health[0] == 503 and health[2]["services"]["psom"] is False
        assert all(took < GATEWAY_TIMEOUT + 1.0 for _, _, took in answers), "a request hung"
        assert {s for _, s, _ in answers} <= {200, 503, 504}
    finally:
        net.set_link("psom", up=True)
    restored = time.monotonic()
    recovered = http.wait_status("/healthz", 200, 30)
    status, _, reply = http.complete()
    assert status == 200 and len(reply["x"]) == 15
    assert all(p.poll() is None for p in processes.values()), "a process was restarted"
    timeouts = sum(s == 504 for _, s, _ in answers)
    print(f"\nmultihost: link cut -> 503 after {degraded:.2f} s (lease {LEASE_MS} ms; "
          f"{timeouts} of {len(answers)} requests meanwhile 504 after {GATEWAY_TIMEOUT:g} s); "
          f"link back -> 200 after {time.monotonic() - restored:.2f} s "
          f"(healthz {recovered:.2f} s)")
