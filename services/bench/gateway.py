"""``sensorimotor bench gateway``: what each layer costs, from a numpy call to an HTTP request.

In one run, on the same queries of the built-in ``puma-ik`` model (poses from random
joint angles in the training box):

- latency: each query in turn ``PSOM.complete`` in this process, then the PSOM
  server's ``complete`` queryable over Zenoh, then the gateway's ``POST
  /v1/models/puma-ik/complete`` over a keep-alive connection; interleaved so that a
  busy machine's load falls on the three alike. The overheads are medians of the
  per-query differences;
- sustained rate: ``--concurrency`` requests in flight for ``--duration`` seconds over
  Zenoh, then over HTTP (a minimal asyncio HTTP/1.1 client, so that the client's own
  cost stays small beside the server's on a 2-core machine).

Two query kinds: ``ik`` (the 9 pose components given, the 6 angles completed: the
paper's use) and ``fk`` (the 6 angles given, the pose completed). The system under
test is started here (router, PSOM server, gateway, each its own process, on free
loopback ports, the bench joining as a loopback peer) unless ``--url`` and
``--connect`` name a running one. With ``--record`` the sustained HTTP phase runs
again with the recorder subscribed, to show what recording costs.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from sensorimotor.service import client
from sensorimotor.service.client import AliveServices
from sensorimotor.service.config import ZenohSettings, open_session
from sensorimotor.service.keys import Keys
from sensorimotor_services.bench.harness import LoopbackSystem, closed_loop, latency_ms, log
from sensorimotor_services.bench.http_client import KeepAliveHttp
from sensorimotor_services.common import (
    is_loopback_endpoint,
    non_negative_int,
    positive_float,
    positive_int,
)

DESCRIPTION = ("HTTP, Zenoh and in-process completion latency and sustained rate (puma-ik), "
               "so that each layer's overhead shows")
MODEL = "puma-ik"
PATH = f"/v1/models/{MODEL}/complete"
TARGETS = {"http_p50_ms": 3.0, "http_req_per_s": 500.0, "zenoh_p50_ms": 1.0}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--queries", type=positive_int, default=200, metavar="N",
                        help="distinct queries (default 200)")
    parser.add_argument("--requests", type=positive_int, default=400, metavar="N",
                        help="sequential requests per layer for latency (default 400)")
    parser.add_argument("--duration", type=positive_float, default=5.0, metavar="S",
                        help="seconds of sustained load per layer (default 5)")
    parser.add_argument("--concurrency", type=positive_int, default=8, metavar="N",
                        help="requests in flight (default 8)")
    parser.add_argument("--kinds", default="ik,fk", metavar="LIST",
                        help="comma-separated query kinds: ik (the pose given), fk (the angles "
                        "given); default ik,fk")
    parser.add_argument("--seed", type=non_negative_int, default=0, metavar="N",
                        help="random seed of the queries (default 0)")
    parser.add_argument("--url", help="a running gateway (else one is started)")
    parser.add_argument("--connect", metavar="ENDPOINT", help="its Zenoh router")
    parser.add_argument("--namespace", default="sensorimotor", metavar="NS",
                        help="with --url/--connect (default sensorimotor)")
    parser.add_argument("--record", action="store_true",
                        help="repeat the sustained HTTP load with the recorder running")
    parser.add_argument("--record-rounds", type=positive_int, default=3, metavar="N",
                        help="with --record: alternating rounds without/with it (default 3)")


# -- queries ---------------------------------------------------------------------------------
def make_queries(kind: str, n: int, seed: int) -> list[dict[str, Any]]:
    from sensorimotor.kinematics import puma

    rng = np.random.default_rng(seed)
    q = rng.uniform(puma.RANGES[:, 0], puma.RANGES[:, 1], size=(n, 6))
    e = puma.embed(q)
    if kind == "ik":
        return [{"x": [None] * 6 + row[6:].tolist()} for row in e]
    return [{"x": row[:6].tolist() + [None] * 9} for row in e]


def stats(seconds: list[float]) -> dict[str, float | None]:
    return {**latency_ms(seconds, ("p50", "p99", "mean")), "n": len(seconds)}


# -- Zenoh -----------------------------------------------------------------------------------
async def _zenoh_load(session, keys: Keys, payloads: list[bytes], duration: float,
                      concurrency: int) -> dict:
    key = keys.psom_complete(MODEL)

    async def send(i: int) -> bool:
        try:
            await client.query_async(session, key, payload=payloads[i % len(payloads)],
                                     parse=False)
            return True
        except client.ServiceError:
            return False

    return _sustained(*await closed_loop(send, duration, concurrency), concurrency)


def _sustained(times: list[float], errors: int, elapsed: float, concurrency: int) -> dict:
    out = {"concurrency": concurrency, "seconds": round(elapsed, 2), "requests": len(times),
           "errors": errors, "req_per_s": round(len(times) / elapsed, 1)}
    if times:
        out.update({k: v for k, v in stats(times).items() if k != "n"})
    return out


# -- HTTP --------------------------------------------------------------------------------------
async def _http_load(url: str, payloads: list[bytes], duration: float,
                     concurrency: int) -> dict:
    http = KeepAliveHttp.for_url(url, size=concurrency)  # a connection per request in flight

    async def send(i: int) -> bool:
        try:
            return await http.request("POST", PATH, payloads[i % len(payloads)]) == 200
        except (OSError, asyncio.IncompleteReadError, ValueError):
            return False

    try:
        return _sustained(*await closed_loop(send, duration, concurrency), concurrency)
    finally:
        http.close()


# -- the system under test ---------------------------------------------------------------------
class _System(LoopbackSystem):
    """Router, PSOM server and gateway as processes, like ``sensorimotor up``."""

    def __init__(self, record: bool) -> None:
        super().__init__("bench")
        self.record = record

    def start(self, session_settings: ZenohSettings) -> None:
        self.start_router()
        common = ["--connect", self.endpoint]
        self.spawn("psom", "--models-dir", str(self.models_dir), *common)
        self.spawn("gateway", "--port", self.http_port, *common)

    def start_recorder(self, index: int = 0) -> Path:
        path = Path(self.tmp.name) / f"bench-{index}.mcap"
        self.spawn("recorder", str(path), "--connect", self.endpoint)
        return path

    def close(self) -> None:
        super().close(("recorder", "gateway", "psom", "router"))


def _log(text: str) -> None:
    log("gateway", text)


def run(args: argparse.Namespace) -> dict:
    system = None if args.url else _System(args.record)
    namespace = system.namespace if system else args.namespace
    endpoint = system.endpoint if system else (args.connect or "tcp/127.0.0.1:7447")
    url = system.url if system else args.url
    # a loopback peer, like the services under 'sensorimotor up' (a client would add the
    # router's hop to every query: measured p50 3.9 ms against 2.1 ms on a busy machine)
    mode = "peer" if is_loopback_endpoint(endpoint) else "client"
    settings = ZenohSettings(mode=mode, connect=(endpoint,), namespace=namespace)
    result: dict[str, Any] = {
        "benchmark": "gateway", "model": MODEL,
        "machine": {"cpus": os.cpu_count(), "load_avg_1min": round(os.getloadavg()[0], 2)},
        "config": {k: getattr(args, k) for k in ("queries", "requests", "duration",
                                                  "concurrency", "seed")},
        "kinds": {}, "targets": TARGETS,
    }
    try:
        if system:
            _log("starting router, PSOM server and gateway")
            system.start(settings)
        with open_session(settings) as session, AliveServices(session, Keys(namespace)) as alive:
            if not alive.wait_for(["psom", "gateway"], 60):
                raise RuntimeError(f"psom/gateway not alive in namespace {namespace}")
            for kind in [k.strip() for k in args.kinds.split(",") if k.strip()]:
                result["kinds"][kind] = _measure(kind, args, session, Keys(namespace), url)
            if args.record and system:
                result["recording"] = _recording(args, system, alive, url)
    finally:
        if system:
            system.close()
    return result


def _measure(kind: str, args, session, keys: Keys, url: str) -> dict:
    queries = make_queries(kind, args.queries, args.seed)
    payloads = [json.dumps(q).encode() for q in queries]
    for payload in payloads[:20]:  # warm the Zenoh path up
        client.query(session, keys.psom_complete(MODEL), payload=payload)
    _log(f"{kind}: latency, the three layers interleaved query by query")
    out: dict[str, Any] = asyncio.run(_interleaved(queries, payloads, session, keys, url,
                                                   args.requests))
    _log(f"{kind}: sustained Zenoh load")
    out["zenoh"]["sustained"] = asyncio.run(_zenoh_load(session, keys, payloads,
                                                        args.duration, args.concurrency))
    _log(f"{kind}: sustained HTTP load")
    out["http"]["sustained"] = asyncio.run(_http_load(url, payloads, args.duration,
                                                      args.concurrency))
    web, zen, sustained = out["http"], out["zenoh"], out["http"]["sustained"]
    out["targets_met"] = {
        "http_p50_le_3ms": web["p50_ms"] <= TARGETS["http_p50_ms"],
        "http_ge_500_req_per_s_zero_errors": (sustained["req_per_s"] >= TARGETS["http_req_per_s"]
                                              and sustained["errors"] == 0),
        "zenoh_p50_le_1ms": zen["p50_ms"] <= TARGETS["zenoh_p50_ms"],
    }
    return out


async def _interleaved(queries: list[dict], payloads: list[bytes], session, keys: Keys,
                       url: str, requests: int) -> dict:
    """Each query in process, over Zenoh and over HTTP in turn, so that the load of a busy
    machine falls on the three alike; overheads are medians of per-query differences."""
    from sensorimotor.models.builtin import BUILTIN_MODELS

    psom = BUILTIN_MODELS[MODEL]()
    X = [np.array([np.nan if v is None else v for v in q["x"]]) for q in queries]
    key = keys.psom_complete(MODEL)
    http = KeepAliveHttp.for_url(url, size=1)
    times = {"in_process": [], "zenoh": [], "http": []}
    errors = 0
    try:
        for _ in range(20):
            await http.request("POST", PATH, payloads[0])
        for i in range(requests):
            j = i % len(queries)
            started = time.perf_counter()
            psom.complete(X[j])
            times["in_process"].append(time.perf_counter() - started)
            started = time.perf_counter()
            client.query(session, key, payload=payloads[j])
            times["zenoh"].append(time.perf_counter() - started)
            started = time.perf_counter()
            errors += await http.request("POST", PATH, payloads[j]) != 200
            times["http"].append(time.perf_counter() - started)
    finally:
        http.close()
    out: dict[str, Any] = {layer: stats(t) for layer, t in times.items()}
    out["http"]["errors"] = errors
    inp, zen, web = (np.asarray(times[k]) * 1e3 for k in ("in_process", "zenoh", "http"))
    out["overhead_ms"] = {"zenoh_over_in_process_p50": round(float(np.median(zen - inp)), 3),
                          "http_over_zenoh_p50": round(float(np.median(web - zen)), 3)}
    return out


async def _sequential_http(url: str, payloads: list[bytes], n: int) -> float:
    """Median latency (ms) of ``n`` HTTP completions sent one at a time."""
    http = KeepAliveHttp.for_url(url, size=1)
    times = []
    try:
        for i in range(n):
            started = time.perf_counter()
            await http.request("POST", PATH, payloads[i % len(payloads)])
            times.append(time.perf_counter() - started)
    finally:
        http.close()
    return round(float(np.median(times)) * 1e3, 3)


def _recording(args, system: _System, alive: AliveServices, url: str) -> dict:
    """Without and with the recorder, in alternating rounds (the machine's load drifts;
    alternating keeps the comparison fair): each round's sequential HTTP latency (how much
    recording slows an exchange) and sustained HTTP rate (how much capacity it takes on a
    saturated machine), and a check that each recording holds every HTTP exchange and every
    PSOM exchange of its round."""
    from sensorimotor.recording import open_recording

    payloads = [json.dumps(q).encode() for q in make_queries("ik", args.queries, args.seed)]
    rounds: dict[str, list[dict]] = {"without": [], "with": []}
    kept: list[dict] = []
    for r in range(args.record_rounds):
        _log(f"recording round {r + 1}/{args.record_rounds}: sustained HTTP load without, "
             "then with, the recorder")
        unrecorded = asyncio.run(_http_load(url, payloads, args.duration, args.concurrency))
        unrecorded["sequential_p50_ms"] = asyncio.run(_sequential_http(url, payloads,
                                                                       args.requests))
        rounds["without"].append(unrecorded)
        path = system.start_recorder(r)
        if not alive.wait_for(["recorder"], 60):
            return {"error": "the recorder did not start"}
        time.sleep(0.5)  # let the publishers learn of the recorder's subscription
        sequential = asyncio.run(_sequential_http(url, payloads, args.requests))
        loaded = asyncio.run(_http_load(url, payloads, args.duration, args.concurrency))
        loaded["sequential_p50_ms"] = sequential
        rounds["with"].append(loaded)
        system.stop("recorder")
        alive.wait_for(["recorder"], 10, alive=False)
        topics = [m.topic for m in open_recording(path, require_complete=True).messages]
        kept.append({"requests": loaded["requests"] + loaded["errors"] + args.requests,
                     "http_exchanges": sum(t.endswith("/gateway/http") for t in topics),
                     "psom_exchanges": sum("/exchange/psom/complete" in t for t in topics)})
    rate = {k: float(np.median([x["req_per_s"] for x in v])) for k, v in rounds.items()}
    p50 = {k: float(np.median([x["p50_ms"] for x in v])) for k, v in rounds.items()}
    one = {k: float(np.median([x["sequential_p50_ms"] for x in v])) for k, v in rounds.items()}
    return {"rounds": rounds, "recorded": kept,
            "median_req_per_s": rate, "median_p50_ms": p50,
            "median_sequential_p50_ms": one,
            "latency_slowdown": round(one["with"] / one["without"] - 1, 3),
            "slowdown": round(1 - rate["with"] / rate["without"], 3),
            "p50_ratio": round(p50["with"] / p50["without"], 3),
            "nothing_lost": all(k["http_exchanges"] == k["psom_exchanges"] == k["requests"]
                                for k in kept),
            "target_slowdown_le": 0.10}
