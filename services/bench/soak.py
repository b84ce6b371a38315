"""``sensorimotor bench soak [--seconds N]``: a bounded mixed load at a fixed rate, recorded.

It starts its own system on free loopback ports (router, PSOM server, gateway, the
arm simulator when installed, and the recorder), each its own process, and sends
for ``--seconds`` (default 60) at ``--rate`` requests per second (default 300), open
loop (each request leaves at its scheduled time whether or not earlier ones have
been answered; latency counts from that time, so a stall is not hidden):

=================  =========================================================  ======
kind               request                                                    share
=================  =========================================================  ======
http-complete      ``POST /v1/models/puma-ik/complete`` (IK of a pose)        35 %
zenoh-complete     ``<ns>/psom/puma-ik/complete`` straight over Zenoh         25 %
http-batch         ``POST .../puma-position/complete-batch`` (8 queries)       8 %
zenoh-batch        ``<ns>/psom/puma-position/complete-batch``                  4 %
http-models        ``GET /v1/models``                                          8 %
http-model         ``GET /v1/models/puma-ik``                                  8 %
arm-fk / arm-state ``POST /v1/arms/puma/fk``, ``GET /v1/arms/puma/state``       6 % each
=================  =========================================================  ======

and arm joint commands published on ``<ns>/arm/puma/joints/cmd`` (10 a second)
while the simulator runs (its cameras off: the load is the requests). Without the
simulator the arm share goes to ``http-complete``.

It reports requests sent and answered, errors, p50/p99 latency (all and per kind),
the resident memory of every service process (and its children) after a warm-up and
at the end, and the recorded exchanges against the answered requests (the recorder
runs throughout; it is stopped with SIGTERM, so its file is complete). Targets:
300 req/s for 60 s with zero errors, p99 <= 20 ms, memory growth <= 10 %,
recorded == answered.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import subprocess
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from sensorimotor.service import client
from sensorimotor.service.client import AliveServices
from sensorimotor.service.config import ZenohSettings, open_session
from sensorimotor.service.errors import ServiceError
from sensorimotor.service.keys import Keys
from sensorimotor_services import registry
from sensorimotor_services.bench.harness import LoopbackSystem, latency_ms, log
from sensorimotor_services.bench.http_client import KeepAliveHttp
from sensorimotor_services.common import (
    non_negative_float,
    non_negative_int,
    positive_float,
    positive_int,
)

DESCRIPTION = ("a bounded mixed load (completions, batches, model reads, arm commands) at a "
               "fixed rate through the gateway and over Zenoh, recorded: errors, latency, "
               "memory, recorded vs answered")
TARGETS = {"req_per_s": 300.0, "seconds": 60.0, "errors": 0, "p99_ms": 20.0,
           "memory_growth": 0.10}
SOAK_PARAMETER = "origin=soak"
MIX = {"http-complete": 0.35, "zenoh-complete": 0.25, "http-batch": 0.08, "zenoh-batch": 0.04,
       "http-models": 0.08, "http-model": 0.08, "arm-fk": 0.06, "arm-state": 0.06}
ARM = "puma"
HOME = [0.0, 0.7853981633974483, -3.141592653589793, 0.0, 0.7853981633974483, 0.0]
COMMANDS_PER_S = 10.0
REQUEST_TIMEOUT = 10.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seconds", type=positive_float, default=60.0, metavar="S",
                        help="load duration (default 60)")
    parser.add_argument("--rate", type=positive_float, default=300.0, metavar="HZ",
                        help="requests per second (default 300)")
    parser.add_argument("--warmup", type=non_negative_float, default=3.0, metavar="S",
                        help="seconds of load before measuring (default 3)")
    parser.add_argument("--batch-size", type=positive_int, default=8, metavar="N",
                        help="queries per batch (default 8)")
    parser.add_argument("--max-in-flight", type=positive_int, default=256, metavar="N",
                        help="requests outstanding before new ones count as errors (default 256)")
    parser.add_argument("--no-arm", action="store_true", help="leave the arm simulator out")
    parser.add_argument("--seed", type=non_negative_int, default=0, metavar="N",
                        help="random seed of the request mix (default 0)")


# -- what is sent ------------------------------------------------------------------------------
def _kinds(arm: bool) -> tuple[list[str], np.ndarray]:
    mix = dict(MIX)
    if not arm:
        mix["http-complete"] += mix.pop("arm-fk") + mix.pop("arm-state")
    kinds = list(mix)
    weights = np.array([mix[k] for k in kinds])
    return kinds, weights / weights.sum()


def _payloads(seed: int, batch_size: int) -> dict[str, list[bytes]]:
    from sensorimotor.kinematics import puma

    rng = np.random.default_rng(seed)
    q = rng.uniform(puma.RANGES[:, 0], puma.RANGES[:, 1], size=(64, 6))
    ik = [json.dumps({"x": [None] * 6 + row[6:].tolist()}).encode() for row in puma.embed(q)]
    targets = rng.uniform([0.4, -0.2, 0.0], [0.6, 0.2, 0.3], size=(64 * batch_size, 3))
    batches = [json.dumps({"queries": [{"x": [None, None, None, *t]}
                                       for t in targets[i:i + batch_size].tolist()]}).encode()
               for i in range(0, len(targets), batch_size)]
    joints = [json.dumps({"joints": (np.array(HOME) + rng.uniform(-0.2, 0.2, 6)).tolist()})
              .encode() for _ in range(64)]
    return {"ik": ik, "batch": batches, "joints": joints}


# -- the load ----------------------------------------------------------------------------------
class _Load:
    """Sends the mix at a fixed rate and keeps every outcome."""

    def __init__(self, args, session, keys: Keys, url: str, arm: bool) -> None:
        self.args, self.session, self.keys, self.arm = args, session, keys, arm
        self.http = KeepAliveHttp.for_url(url)
        self.kinds, self.weights = _kinds(arm)
        self.payloads = _payloads(args.seed, args.batch_size)
        self.latency: dict[str, list[float]] = {k: [] for k in self.kinds}
        self.errors: Counter = Counter()
        self.error_examples: list[str] = []
        self.sent = self.answered = self.commands = self.refused = 0
        self.in_flight = 0
        self.timeline: list[tuple[float, float]] = []  # (due, latency) of each success
        self.started = 0.0

    async def _one(self, kind: str, i: int, due: float) -> None:
        loop = asyncio.get_running_loop()
        ok, detail = True, ""
        try:
            ok, detail = await asyncio.wait_for(self._send(kind, i), REQUEST_TIMEOUT + 2)
            self.answered += 1
        except ServiceError as exc:  # a Zenoh error reply: answered, but an error
            self.answered += 1
            ok, detail = False, f"{exc.code}: {exc}"
        except (OSError, asyncio.IncompleteReadError, ValueError, TimeoutError,
                zenoh.ZError) as exc:
            ok, detail = False, f"{type(exc).__name__}: {exc}"
        finally:
            self.in_flight -= 1
        if ok:
            self.latency[kind].append(loop.time() - due)
            self.timeline.append((due, loop.time() - due))
        else:
            self.errors[kind] += 1
            if len(self.error_examples) < 10:
                self.error_examples.append(f"{kind}: {detail}"[:300])

    async def _send(self, kind: str, i: int) -> tuple[bool, str]:
        p, k = self.payloads, self.keys
        if kind in ("zenoh-complete", "zenoh-batch"):
            key = (k.psom_complete("puma-ik") if kind == "zenoh-complete"
                   else k.psom_complete_batch("puma-position"))
            body = p["ik"][i % 64] if kind == "zenoh-complete" else p["batch"][i % 64]
            await client.query_async(self.session, key, payload=body, parse=False,
                                     timeout=REQUEST_TIMEOUT, parameters=SOAK_PARAMETER)
            return True, ""
        method, path, body = {
            "http-complete": ("POST", "/v1/models/puma-ik/complete", p["ik"][i % 64]),
            "http-batch": ("POST", "/v1/models/puma-position/complete-batch",
                           p["batch"][i % 64]),
            "http-models": ("GET", "/v1/models", None),
            "http-model": ("GET", "/v1/models/puma-ik", None),
            "arm-fk": ("POST", f"/v1/arms/{ARM}/fk", p["joints"][i % 64]),
            "arm-state": ("GET", f"/v1/arms/{ARM}/state", None),
        }[kind]
        status = await self.http.request(method, path, body)
        return 200 <= status < 300, f"HTTP {status}"

    async def run(self, seconds: float) -> dict[str, Any]:
        """Send for ``seconds``; return when every request has its outcome."""
        loop = asyncio.get_running_loop()
        rng = np.random.default_rng(self.args.seed)
        n = int(seconds * self.args.rate)
        schedule = rng.choice(len(self.kinds), size=n, p=self.weights)
        tasks: set[asyncio.Task] = set()
        commands = asyncio.create_task(self._commands(seconds)) if self.arm else None
        started = self.started = loop.time()
        wall = time.time_ns()
        lateness = 0.0
        for i in range(n):
            due = started + i / self.args.rate
            delay = due - loop.time()
            if delay > 0:
                await asyncio.sleep(delay)  # pacing at the fixed rate
            lateness = max(lateness, loop.time() - due)
            kind = self.kinds[schedule[i]]
            self.sent += 1
            if self.in_flight >= self.args.max_in_flight:
                self.errors[kind] += 1
                self.refused += 1
                continue
            self.in_flight += 1
            task = asyncio.create_task(self._one(kind, i, due))
            tasks.add(task)
            task.add_done_callback(tasks.discard)
        if tasks:
            await asyncio.wait(set(tasks), timeout=REQUEST_TIMEOUT + 5)
        if commands is not None:
            await commands
        return {"seconds": loop.time() - started, "wall_start_ns": wall,
                "max_send_lateness_ms": round(lateness * 1e3, 2)}

    async def _commands(self, seconds: float) -> None:
        key = self.keys.arm_joint_command(ARM)
        publisher = self.session.declare_publisher(key)
        loop = asyncio.get_running_loop()
        started = loop.time()
        try:
            for i in range(int(seconds * COMMANDS_PER_S)):
                delay = started + i / COMMANDS_PER_S - loop.time()
                if delay > 0:
                    await asyncio.sleep(delay)  # pacing
                publisher.put(self.payloads["joints"][i % 64])
                self.commands += 1
        finally:
            publisher.undeclare()

    def summary(self) -> dict[str, Any]:
        every = [t for times in self.latency.values() for t in times]
        return {
            "sent": self.sent, "answered": self.answered,
            "errors": int(sum(self.errors.values())), "errors_by_kind": dict(self.errors),
            "refused_in_flight_cap": self.refused,
            "error_examples": self.error_examples, **_stats(every),
            "by_kind": {k: {"n": len(t), **_stats(t), "errors": self.errors.get(k, 0)}
                        for k, t in self.latency.items()},
            "arm_commands_published": self.commands,
            "seconds_over_20ms_p99": self._slow_seconds(),
        }

    def _slow_seconds(self) -> dict[str, Any]:
        """Per second of the run: how many had p99 over 20 ms, and the worst few."""
        buckets: dict[int, list[float]] = {}
        for due, took in self.timeline:
            buckets.setdefault(int(due - self.started), []).append(took)
        p99 = {s: float(np.percentile(v, 99)) * 1e3 for s, v in buckets.items()}
        worst = sorted(p99, key=p99.get, reverse=True)[:5]
        return {"count": sum(v > TARGETS["p99_ms"] for v in p99.values()),
                "of": len(p99), "worst": {str(s): round(p99[s], 1) for s in sorted(worst)}}


def _stats(seconds: list[float]) -> dict[str, float | None]:
    return latency_ms(seconds, ("p50", "p99", "max"))


# -- the system ----------------------------------------------------------------------------------
class _System(LoopbackSystem):
    """Router, services and recorder as processes on loopback, like ``sensorimotor up``."""

    def __init__(self, arm: bool) -> None:
        super().__init__("soak")
        self.recording = Path(self.tmp.name) / "soak.mcap"
        self.arm = arm

    def start(self) -> list[str]:
        self.start_router()
        common = ("--connect", self.endpoint)
        self.spawn("recorder", str(self.recording), *common)
        self.spawn("psom", "--models-dir", str(self.models_dir), *common)
        if self.arm:
            self.spawn("arm-sim", "--camera-rate", "0", "--hand-rate", "0", *common)
        self.spawn("gateway", "--port", self.http_port, *common)
        return [n for n in self.processes if n != "router"]

    def close(self) -> None:
        super().close(("recorder", "gateway", "arm-sim", "psom", "router"))


def _children(pid: int) -> list[int]:
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            found.append(int(stat.parent.name))
    return found


def _rss_mib(pid: int) -> float:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return 0.0


def _cpu_s(pid: int) -> float:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _cpu(processes: dict[str, subprocess.Popen]) -> dict[str, float]:
    """CPU seconds used so far by each service process with its children."""
    return {name: _cpu_s(p.pid) + sum(_cpu_s(c) for c in _children(p.pid))
            for name, p in processes.items()}


def _memory(processes: dict[str, subprocess.Popen]) -> dict[str, float]:
    """Resident MiB of each service process with its children (e.g. batch processes)."""
    return {name: round(_rss_mib(p.pid) + sum(_rss_mib(c) for c in _children(p.pid)), 1)
            for name, p in processes.items()}


def _recorded(path: Path, keys: Keys, since_ns: int) -> dict[str, int]:
    """Exchanges in the recording from ``since_ns`` on: HTTP, direct Zenoh, arm commands."""
    from sensorimotor.recording import open_recording

    recording = open_recording(path, require_complete=True)
    http = zenoh_direct = via_gateway = commands = 0
    exchange = keys.exchange_any()[:-2]
    for message in recording.messages:
        if message.topic == keys.arm_joint_command(ARM):
            commands += message.log_time >= since_ns
            continue
        if message.topic != keys.http_exchange() and not message.topic.startswith(exchange):
            continue
        doc = message.decoded()
        stamp = doc.get("request_time") or {}
        if stamp.get("sec", 0) * 1_000_000_000 + stamp.get("nsec", 0) < since_ns:
            continue
        if message.topic == keys.http_exchange():
            http += 1
        elif SOAK_PARAMETER in (doc.get("parameters") or "").split(";"):
            zenoh_direct += 1
        elif "origin=gateway" in (doc.get("parameters") or ""):
            via_gateway += 1
    return {"http_exchanges": http, "zenoh_exchanges_direct": zenoh_direct,
            "zenoh_exchanges_for_http": via_gateway, "arm_commands": commands,
            "recording_complete": recording.complete, "messages": len(recording.messages)}


def _log(text: str) -> None:
    log("soak", text)


def run(args: argparse.Namespace) -> dict:
    arm = not args.no_arm and "arm-sim" in registry.available()
    system = _System(arm)
    keys = Keys(system.namespace)
    settings = ZenohSettings(mode="peer", connect=(system.endpoint,), namespace=system.namespace)
    result: dict[str, Any] = {
        "benchmark": "soak", "targets": TARGETS,
        "machine": {"cpus": os.cpu_count(), "load_avg_1min": round(os.getloadavg()[0], 2)},
        "config": {"seconds": args.seconds, "rate": args.rate, "warmup": args.warmup,
                   "batch_size": args.batch_size, "arm": arm, "seed": args.seed,
                   "mix": dict(zip(*_kinds(arm), strict=True))},
    }
    try:
        _log("starting router, recorder, PSOM server, " + ("arm simulator, " if arm else "")
             + "gateway")
        services = system.start()
        with open_session(settings) as session, AliveServices(session, keys) as alive:
            if not alive.wait_for(services, 120):
                raise RuntimeError(f"not all of {services} came up in {system.namespace}")
            _log(f"warm-up: {args.warmup:g} s")
            warm = _Load(args, session, keys, system.url, arm)
            asyncio.run(warm.run(args.warmup))
            services_only = dict(system.processes)
            memory_start = _memory(services_only)
            cpu_start, own_start = _cpu(services_only), time.process_time()
            _log(f"load: {args.rate:g} req/s for {args.seconds:g} s")
            load = _Load(args, session, keys, system.url, arm)
            timing = asyncio.run(load.run(args.seconds))
            memory_end = _memory(services_only)
            cpu_end, own_end = _cpu(services_only), time.process_time()
            result["load"] = {**load.summary(), "seconds": round(timing["seconds"], 2),
                              "req_per_s_sent": round(load.sent / timing["seconds"], 1),
                              "max_send_lateness_ms": timing["max_send_lateness_ms"]}
            result["cpu_ms_per_request"] = {
                **{name: round((cpu_end[name] - cpu_start[name]) * 1e3 / max(load.sent, 1), 3)
                   for name in cpu_start},
                "bench_client": round((own_end - own_start) * 1e3 / max(load.sent, 1), 3)}
            result["memory_mib"] = {
                name: {"start": memory_start[name], "end": memory_end[name],
                       "growth": round(memory_end[name] / memory_start[name] - 1, 4)
                       if memory_start[name] else None} for name in memory_start}
        _log("stopping the recorder (SIGTERM) and reading its file")
        recorder_exit = system.stop("recorder")
        recorded = _recorded(system.recording, keys, timing["wall_start_ns"])
        recorded["recorder_exit"] = recorder_exit
        recorded["exchanges"] = recorded["http_exchanges"] + recorded["zenoh_exchanges_direct"]
        result["recorded"] = recorded
    finally:
        system.close()
    load = result["load"]
    growth = [m["growth"] for m in result["memory_mib"].values() if m["growth"] is not None]
    result["targets_met"] = {
        "rate_and_duration": (load["req_per_s_sent"] >= TARGETS["req_per_s"] * 0.99
                              and args.seconds >= TARGETS["seconds"]),
        "zero_errors": load["errors"] == 0,
        "p99_le_20ms": load["p99_ms"] is not None and load["p99_ms"] <= TARGETS["p99_ms"],
        "memory_growth_le_10pct": bool(growth) and max(growth) <= TARGETS["memory_growth"],
        "recorded_eq_answered": result["recorded"]["exchanges"] == load["answered"],
        "every_http_exchange_has_its_zenoh_exchange": (
            result["recorded"]["zenoh_exchanges_for_http"] == result["recorded"]["http_exchanges"]),
    }
    return result
