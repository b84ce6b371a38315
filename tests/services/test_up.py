"""``sensorimotor up``: everything starts, answers, and stops with no process left behind."""

from __future__ import annotations

import argparse
import json
import os
import queue
import select
import shlex
import signal
import subprocess
import threading
import time
import uuid
from pathlib import Path

import httpx
import pytest
import zenoh
from pydantic import ValidationError

from sensorimotor_services.gateway import main as gateway_main


def descendants(pid: int) -> set[int]:
    """Every process below ``pid`` (from /proc)."""
    parents: dict[int, int] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            text = stat.read_text()
        except OSError:
            continue
        parents[int(stat.parent.name)] = int(text.rsplit(")", 1)[1].split()[1])
    found, frontier = set(), {pid}
    while frontier:
        frontier = {child for child, parent in parents.items() if parent in frontier}
        found |= frontier
    return found


def running(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def read_banner(process: subprocess.Popen, timeout: float = 90.0) -> str:
    lines: queue.Queue[str | None] = queue.Queue()

    def pump() -> None:
        for line in process.stdout:
            lines.put(line)
        lines.put(None)

    threading.Thread(target=pump, daemon=True).start()
    text, deadline = "", time.monotonic() + timeout
    while "Ctrl-C stops everything." not in text:
        line = lines.get(timeout=max(deadline - time.monotonic(), 0.01))
        assert line is not None, f"up exited ({process.wait()}) before its banner:\n{text}"
        text += line
    return text


def start_up(tools, tmp_path: Path, *extra: str) -> tuple[subprocess.Popen, str, int, str]:
    endpoint, port = f"tcp/127.0.0.1:{tools.free_port()}", tools.free_port()
    namespace = f"smup-{uuid.uuid4().hex[:8]}"
    process = tools.spawn("up", "--zenoh-endpoint", endpoint, "--port", str(port), "--namespace",
                    namespace, "--models-dir", str(tmp_path / "models"), "--log-level",
                    "WARNING", *extra, stdout=subprocess.PIPE, text=True,
                    start_new_session=True)
    return process, endpoint, port, namespace


def assert_all_gone(pids: set[int], timeout: float = 30.0) -> None:
    # Generous: a service's orderly stop (undeclare, close its Zenoh session, end its batch
    # processes) took 15 s once on a loaded 2-core CI machine.
    # The processes are not this test's children: a pidfd (Linux >= 5.3) is the event of
    # each one's end; without pidfds, /proc is polled.
    deadline = time.monotonic() + timeout
    for pid in pids:
        try:
            fd = os.pidfd_open(pid)
        except ProcessLookupError:
            continue  # gone already
        except OSError:  # no pidfds here
            break
        try:
            ready = select.poll()
            ready.register(fd, select.POLLIN)
            ready.poll(max(deadline - time.monotonic(), 0.0) * 1000)
        finally:
            os.close(fd)
    while any(running(p) for p in pids):
        assert time.monotonic() < deadline, f"left running: {[p for p in pids if running(p)]}"
        time.sleep(0.05)


def test_up_serves_the_curl_example_and_ctrl_c_stops_everything(tools, tmp_path):
    process, endpoint, port, _ = start_up(tools, tmp_path)
    try:
        banner = read_banner(process)
        assert f"http://127.0.0.1:{port}" in banner and endpoint in banner
        # the banner's curl example, sent as printed (URL, header and body)
        words = shlex.split(banner.split("curl ", 1)[1].split("Ctrl-C")[0].replace("\\\n", " "))
        url = next(w for w in words if w.startswith("http://"))
        header = words[words.index("-H") + 1].split(": ")
        response = httpx.post(url, content=words[words.index("-d") + 1],
                              headers={header[0]: header[1]}, timeout=30)
        reply = response.json()
        assert len(reply["x"]) == 15 and reply["converged"], response.text[:300]
        pids = descendants(process.pid)
        assert len(pids) >= 4  # router, psom, its batch process, gateway
    finally:
        os.killpg(process.pid, signal.SIGINT)  # what Ctrl-C in a terminal does
        code = process.wait(30)
    assert code == 0
    assert_all_gone(pids)


def test_up_passes_its_zenoh_config_to_every_process(tools, tmp_path):
    config = tmp_path / "zenoh.json5"
    config.write_text('{"transport": {"link": {"tx": {"lease": 4000}}}}')
    process, endpoint, _, namespace = start_up(tools, tmp_path, "--services", "psom",
                                               "--zenoh-config", str(config))
    try:
        read_banner(process)
        cmdlines = [Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
                    for pid in descendants(process.pid)]
        served = [c for c in cmdlines if b"serve" in c]
        assert len(served) >= 2  # the router and the PSOM server
        assert all(str(config).encode() in c for c in served)
    finally:
        process.send_signal(signal.SIGINT)
        process.wait(30)


def test_up_takes_what_no_option_says_from_the_environment(tools, tmp_path):
    """As every service does: SENSORIMOTOR_NAMESPACE, _ZENOH_ENDPOINT and _ZENOH_CONFIG
    (up passed its own defaults to every process, so the variables did nothing)."""
    config = tmp_path / "zenoh.json5"
    config.write_text('{"transport": {"link": {"tx": {"lease": 4000}}}}')
    endpoint = f"tcp/127.0.0.1:{tools.free_port()}"
    namespace = f"smenv-{uuid.uuid4().hex[:8]}"
    env = {"SENSORIMOTOR_NAMESPACE": namespace, "SENSORIMOTOR_ZENOH_ENDPOINT": endpoint,
           "SENSORIMOTOR_ZENOH_CONFIG": str(config)}
    process = tools.spawn("up", "--services", "psom", "--models-dir", str(tmp_path / "m"),
                          "--log-level", "WARNING", env=env, stdout=subprocess.PIPE, text=True,
                          start_new_session=True)
    try:
        banner = read_banner(process)
        assert f"{endpoint}   (namespace {namespace})" in banner
        cmdlines = [Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
                    for pid in descendants(process.pid)]
        served = [c for c in cmdlines if b"serve" in c]
        assert len(served) >= 2 and all(str(config).encode() in c for c in served)
    finally:
        process.send_signal(signal.SIGINT)
        process.wait(30)


def test_up_gives_the_gateway_only_the_options_it_was_given(monkeypatch):
    """What up was not told, the gateway reads from SENSORIMOTOR_GATEWAY_* as 'serve
    gateway' does; the banner shows where it really listens."""
    parser = argparse.ArgumentParser()
    gateway_main.add_up_arguments(parser)
    monkeypatch.setenv("SENSORIMOTOR_GATEWAY_PORT", "9123")
    args = parser.parse_args([])
    assert gateway_main.up_argv(args) == []
    assert gateway_main.url(args) == "http://127.0.0.1:9123"
    args = parser.parse_args(["--port", "9200", "--host", "localhost"])
    assert gateway_main.up_argv(args) == ["--port", "9200", "--host", "localhost"]
    assert gateway_main.url(args) == "http://localhost:9200"
    monkeypatch.setenv("SENSORIMOTOR_GATEWAY_HOST", "0.0.0.0")  # exposed, and no token
    with pytest.raises(ValidationError, match="SENSORIMOTOR_API_TOKEN"):
        gateway_main.up_argv(parser.parse_args([]))


def test_up_refuses_a_missing_zenoh_config_before_starting_anything(tools, tmp_path):
    process = tools.spawn("up", "--zenoh-endpoint", f"tcp/127.0.0.1:{tools.free_port()}",
                          "--zenoh-config", str(tmp_path / "missing.json5"),
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    out, err = process.communicate(timeout=60)
    assert process.returncode != 0
    assert "missing.json5" in err and "sensorimotor is up" not in out


def test_up_starts_a_subset_and_its_children_die_with_it(tools, tmp_path):
    process, endpoint, _, namespace = start_up(tools, tmp_path, "--services", "psom")
    try:
        banner = read_banner(process)
        assert "gateway" not in banner.split("processes", 1)[1].splitlines()[0]
        config = zenoh.Config()
        config.insert_json5("mode", '"client"')
        config.insert_json5("connect/endpoints", json.dumps([endpoint]))
        with zenoh.open(config) as session:
            replies = list(session.get(f"{namespace}/psom/models", timeout=10))
        assert replies and replies[0].ok is not None
        pids = descendants(process.pid)
        assert len(pids) >= 3  # router, psom, its batch process
    finally:
        process.kill()  # no chance to clean up: the children must notice by themselves
        process.wait(30)
    assert_all_gone(pids)
