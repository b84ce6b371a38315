"""What operations do to a running system: stop a service mid-work, fill its disk, give it
wrong settings. Each test starts what it breaks (real processes on loopback)."""

from __future__ import annotations

import json
import re
import resource
import signal
import subprocess
import threading
import time
from pathlib import Path

import pytest
import zenoh
from samples import Samples  # tests/services/

from sensorimotor.service.client import query
from sensorimotor.service.errors import ServiceUnavailableError
from tests.services.conftest import free_port

HOME = [0.0, 0.7, -2.0, 0.0, 0.7, 0.0]


@pytest.fixture
def router(new_system, tmp_path):
    system = new_system(tmp_path)
    system.start_router()
    yield system
    system.close()


def test_arm_sim_stopped_mid_move_answers_the_move_and_exits_at_once(router, tools):
    process = tools.spawn("serve", "arm-sim", *router.common(), "--camera-rate", "0")
    router.wait_alive("arm-sim", process)
    key = router.keys.arm_op("puma", "move")
    outcome: dict = {}

    def slow_move() -> None:  # 0.05 rad/s over 2 rad: some 40 s, beyond the 30 s default
        try:
            outcome["reply"] = query(router.session, key,
                                     {"joints": [2.0, *HOME[1:]], "speed": 0.05}, timeout=60.0)
        except ServiceUnavailableError as exc:
            outcome["error"] = exc
        outcome["at"] = time.monotonic()

    with Samples(router.session, router.keys.arm_state("puma")) as states:  # 10 per s
        thread = threading.Thread(target=slow_move, daemon=True)
        thread.start()
        states.wait(lambda s: s["moving"], timeout=20.0)  # the arm moves
    # The move has 20+ s to go (joint 2 turns 1.1 rad from the park pose at 0.05 rad/s); an
    # orderly stop on a loaded 2-core machine may take seconds. 10 s tells them apart.
    stopped = time.monotonic()
    assert tools.stop(process, signal.SIGTERM, timeout=10.0) == 0
    assert time.monotonic() - stopped < 10.0, "the stop waited for the move"
    thread.join(10.0)
    assert "error" in outcome, f"the move was answered {outcome.get('reply')}"
    assert outcome["at"] - stopped < 10.0
    assert "stopped before arm puma reached its target" in outcome["error"].message


def _limit_file_size(limit: int):
    def preexec() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return preexec


def test_recorder_whose_file_cannot_grow_stops_and_says_why(router, tools, tmp_path):
    # as with a full disk: the file may not grow past 2 MiB (ulimit -f)
    path = tmp_path / "full.mcap"
    process = tools.spawn("record", str(path), *router.common(), "--compression", "none",
                          "--flush-interval", "0.1", stderr=subprocess.PIPE, text=True,
                          preexec_fn=_limit_file_size(2 << 20))
    try:
        router.wait_alive("recorder", process)
        publisher = router.session.declare_publisher(
            f"{router.namespace}/test/data", congestion_control=zenoh.CongestionControl.BLOCK)
        payload = json.dumps({"pad": "x" * 4000})
        for _ in range(1000):  # 4 MB, twice what the file may hold
            publisher.put(payload)
        publisher.undeclare()
        code = process.wait(20.0)  # it stops by itself: it can record nothing more
    finally:
        tools.stop(process)
    err = process.stderr.read()
    assert code == 2
    assert f"sensorimotor: error: recording to {path} failed: [Errno 27] File too large" in err
    assert "Traceback" not in err
    router.wait_alive("recorder", process, alive=False)


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
def test_recorder_on_a_full_disk_from_the_start_is_one_line(router, tools):
    process = tools.spawn("record", "/dev/full", "--overwrite", *router.common(),
                          stderr=subprocess.PIPE, text=True)
    code = process.wait(30.0)
    err = process.stderr.read()
    assert code == 2
    assert "sensorimotor: error: cannot use /dev/full: No space left on device" in err
    assert "Traceback" not in err


def test_recorder_refuses_to_overwrite_a_recording_and_names_by_start_time(router, tools,
                                                                          tmp_path):
    """A restarted recorder (compose restarts it) opened its file for writing from scratch:
    the earlier recording was gone."""
    earlier = tmp_path / "run.mcap"
    earlier.write_bytes(b"recorded before")
    process = tools.spawn("record", str(earlier), *router.common(), stderr=subprocess.PIPE,
                          text=True)
    assert process.wait(30.0) == 2
    assert "run.mcap exists: a new recording would overwrite it" in process.stderr.read()
    assert earlier.read_bytes() == b"recorded before"
    process = tools.spawn("record", str(tmp_path / "run-{time}.mcap"), "--duration", "1",
                          *router.common(), stdout=subprocess.PIPE, text=True)
    assert process.wait(30.0) == 0
    made = [p.name for p in tmp_path.glob("run-*.mcap")]
    assert len(made) == 1 and re.fullmatch(r"run-\d{8}T\d{6}Z\.mcap", made[0]), made
    assert made[0] in process.stdout.read()


def _stderr_line(process: subprocess.Popen, text: str, timeout: float) -> str | None:
    """The first stderr line of ``process`` holding ``text``, read on a thread (None after
    ``timeout`` s)."""
    found: dict = {}
    done = threading.Event()

    def read() -> None:
        for line in process.stderr:
            if text in line:
                found["line"] = line
                break
        done.set()

    threading.Thread(target=read, daemon=True).start()
    done.wait(timeout)
    return found.get("line")


def test_a_second_psom_server_on_the_namespace_warns(router, tools, tmp_path):
    """Two PSOM servers on one namespace started silently: both answered queries, and an
    upload reached one or both."""
    first = router.start_psom()
    second = tools.spawn("serve", "psom", "--models-dir", str(tmp_path / "second"),
                         *router.common(), stderr=subprocess.PIPE, text=True)
    try:
        line = _stderr_line(second, "another psom service already serves namespace", 30.0)
        assert line is not None and f"namespace {router.namespace}" in line
    finally:
        tools.stop(second)
    assert first.poll() is None


def test_a_peer_that_reaches_nobody_says_so(tools, tmp_path):
    """`serve psom --connect tcp/127.0.0.1:1` in peer mode ran on without a word."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    process = tools.spawn("serve", "psom", "--models-dir", str(tmp_path / "m"), "--connect",
                          endpoint, "--mode", "peer", "--namespace", f"nobody{free_port()}",
                          stderr=subprocess.PIPE, text=True)
    try:
        line = _stderr_line(process, "nothing answers at", 30.0)
        assert line is not None and endpoint in line
    finally:
        tools.stop(process)
