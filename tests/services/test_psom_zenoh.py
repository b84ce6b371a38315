"""The PSOM server over Zenoh: a raw client, exchanges, concurrency (see conftest.System)."""

from __future__ import annotations

import json
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import pytest
import zenoh

from sensorimotor.service import client, messages
from sensorimotor.service.errors import InvalidMessageError, NotFoundError

POSE = [0.6579, -0.0197, -0.0314, 0.9853, 0.0331, -0.1677, -0.1696, 0.313, -0.9345]
QUERY = {"x": [None] * 6 + POSE}


def raw_session(endpoint: str) -> zenoh.Session:
    """A Zenoh session built by hand: nothing of sensorimotor involved."""
    config = zenoh.Config()
    config.insert_json5("mode", '"client"')
    config.insert_json5("connect/endpoints", json.dumps([endpoint]))
    config.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(config)


def raw_get(session: zenoh.Session, key: str, body=None) -> list[tuple[str, dict]]:
    payload = None if body is None else json.dumps(body).encode()
    replies = []
    for reply in session.get(key, payload=payload, timeout=10.0):
        if reply.ok is not None:
            replies.append(("ok", json.loads(reply.ok.payload.to_bytes())))
        else:
            replies.append(("err", json.loads(reply.err.payload.to_bytes())))
    return replies


def test_raw_zenoh_client_lists_and_completes(system):
    ns = system.namespace
    with raw_session(system.endpoint) as session:
        [(kind, listing)] = raw_get(session, f"{ns}/psom/models")
        assert kind == "ok" and "puma-ik" in [m["name"] for m in listing["models"]]
        [(kind, reply)] = raw_get(session, f"{ns}/psom/puma-ik/complete", QUERY)
        assert kind == "ok"
        assert len(reply["x"]) == 15 and reply["x"][6:] == pytest.approx(POSE, abs=0.02)
        assert set(reply) == {"x", "values", "s", "residual", "iterations", "converged",
                              "underdetermined"}
        [(kind, batch)] = raw_get(session, f"{ns}/psom/puma-ik/complete-batch",
                                  {"queries": [QUERY, QUERY]})
        assert kind == "ok" and len(batch["results"]) == 2
        [(kind, error)] = raw_get(session, f"{ns}/psom/nope/complete", QUERY)
        assert kind == "err" and error["error"]["code"] == "unknown_model"
        assert error["error"]["status"] == 404
        [(kind, error)] = raw_get(session, f"{ns}/psom/puma-ik/complete", {"x": [1]})
        assert kind == "err" and error["error"]["status"] == 422


def test_wildcard_queries_never_delete_or_replace(system):
    ns = system.namespace
    with raw_session(system.endpoint) as session:
        replies = raw_get(session, f"{ns}/psom/*/delete")
        assert replies and all(kind == "err" for kind, _ in replies)
        replies = raw_get(session, f"{ns}/psom/**")
        assert all(kind == "err" for kind, body in replies if "deleted" in json.dumps(body))
        [(kind, listing)] = raw_get(session, f"{ns}/psom/models")
        assert {"puma-ik", "puma-position", "redundant-arm"} <= {m["name"]
                                                                 for m in listing["models"]}


def test_every_exchange_is_published(system):
    seen: list[tuple[str, bytes]] = []
    got = threading.Event()

    def keep(sample: zenoh.Sample) -> None:
        raw = sample.payload.to_bytes()
        seen.append((str(sample.key_expr), raw))
        # each exchange is published after its reply, so the loop below may ask several
        # times before the first arrives: wait for the failed query's exchange itself
        if messages.loads(raw).get("model") == "nope":
            got.set()

    subscriber = system.session.declare_subscriber(system.keys.exchange_any(), keep)
    try:
        # the publisher learns of the subscriber asynchronously: ask until an exchange arrives
        deadline = time.monotonic() + 10
        while not seen and time.monotonic() < deadline:
            client.query(system.session, system.keys.psom_complete("puma-ik"), QUERY)
        with pytest.raises(NotFoundError):
            client.query(system.session, system.keys.psom_complete("nope"), QUERY)
        assert got.wait(10)
    finally:
        subscriber.undeclare()
    docs = [(key, messages.validate("exchange", messages.loads(raw))) for key, raw in seen]
    ok = next(d for k, d in docs if k.endswith("/exchange/psom/complete") and "reply" in d)
    assert ok["service"] == "psom" and ok["operation"] == "complete"
    assert ok["model"] == "puma-ik" and ok["request"] == QUERY
    assert len(ok["reply"]["x"]) == 15 and ok["latency_ms"] >= 0
    bad = next(d for _, d in docs if d["model"] == "nope")
    assert bad["error"]["error"]["code"] == "unknown_model"


def test_single_queries_are_not_starved_by_a_slow_batch(system):
    # ~2000 IK problems with 4 starts each: seconds of work in the batch process
    batch = {"queries": [{"x": [None] * 6 + POSE, "n_starts": 4}] * 2000}
    done = threading.Event()
    outcome = {}

    def run_batch() -> None:
        started = time.monotonic()
        outcome["reply"] = client.query(system.session,
                                        system.keys.psom_complete_batch("puma-ik"), batch,
                                        timeout=120)
        outcome["seconds"] = time.monotonic() - started
        done.set()

    thread = threading.Thread(target=run_batch)
    thread.start()
    singles = []
    try:
        for _ in range(20):
            started = time.monotonic()
            client.query(system.session, system.keys.psom_complete("puma-ik"), QUERY)
            singles.append(time.monotonic() - started)
        finished_during_batch = not done.is_set()
    finally:
        thread.join(120)
    assert len(outcome["reply"]["results"]) == 2000
    assert finished_during_batch, (f"the batch ({outcome['seconds']:.2f} s) ended before 20 "
                                   f"single queries did ({sum(singles):.2f} s)")


def test_completions_stay_consistent_while_a_model_is_replaced(system):
    name, key = "parabola-race", system.keys.psom_model_put("parabola-race")

    def doc(k: float) -> dict:
        return {"nodes": [[0.0, 0.5, 1.0]], "prototypes": [[0.0, 0.0], [0.5, 0.25 * k],
                                                           [1.0, k]], "dims": ["u", "u2"]}

    client.query(system.session, key, doc(1.0))
    stop = threading.Event()

    def replace() -> int:
        count = 0
        while not stop.is_set():
            client.query(system.session, key, doc(2.0 if count % 2 else 1.0))
            count += 1
        return count

    def complete(_: int) -> float:
        reply = client.query(system.session, system.keys.psom_complete(name),
                             {"given": {"u": 0.5}})
        return reply["values"]["u2"]

    with ThreadPoolExecutor(5) as pool:
        replacer = pool.submit(replace)
        values = list(pool.map(complete, range(120)))
        stop.set()
        replacements = replacer.result()
    assert replacements >= 2
    assert all(v == pytest.approx(0.25) or v == pytest.approx(0.5) for v in values), values
    client.query(system.session, system.keys.psom_model_delete(name))


def test_malformed_payload_over_zenoh(system):
    with pytest.raises(InvalidMessageError, match="not valid JSON"):
        client.query(system.session, system.keys.psom_complete("puma-ik"), payload=b"{oops")
    with pytest.raises(InvalidMessageError, match="not a number"):
        client.query(system.session, system.keys.psom_complete("puma-ik"),
                     payload=b'{"x": [NaN]}')


def test_read_only_queryables_ignore_any_payload(system):
    """Listing and describing take nothing: a payload, even one that is not JSON, is ignored."""
    keys = system.keys
    for payload in (b"{oops", b'{"x": [NaN]}', b"[1, 2, 3]"):
        listing = client.query(system.session, keys.psom_models(), payload=payload)
        assert "puma-ik" in [m["name"] for m in listing["models"]]
        info = client.query(system.session, keys.psom_model_get("puma-ik"), payload=payload)
        assert info["name"] == "puma-ik"
    with pytest.raises(NotFoundError):  # the key still counts
        client.query(system.session, keys.psom_model_get("nope"), payload=b"{oops")


def test_lone_surrogates_are_refused_as_not_unicode(system):
    """JSON may escape half a surrogate pair; it is not text, and no reply could carry it."""
    with pytest.raises(InvalidMessageError, match="lone surrogate"):
        client.query(system.session, system.keys.psom_complete("puma-ik"),
                     payload=b'{"given": {"\\ud800": 1}}')
    upload = {"nodes": [[0, 1], [0, 1]], "prototypes": [[0, 0, 0], [0, 1, 1], [1, 0, 1],
                                                        [1, 1, 2]], "dims": ["a", "b", "\ud800"]}
    with pytest.raises(InvalidMessageError, match="lone surrogate"):
        client.query(system.session, system.keys.psom_model_put("surrogate"),
                     payload=json.dumps(upload).encode())
    assert "surrogate" not in [m["name"] for m in client.query(
        system.session, system.keys.psom_models())["models"]]
