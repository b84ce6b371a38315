"""Garbage on every Zenoh queryable and subscriber: each is answered with an error (or a
valid reply), or dropped with a log line, and the service keeps serving.

Garbage is drawn by hypothesis: bytes that are not JSON, JSON of the wrong types,
huge arrays, NaN and infinities, deep nesting, empty payloads, odd selector
parameters and wildcard keys. The PSOM server (a real process) answers every query;
the recorder (a real process) records every sample, garbage included, and still
writes a complete file; a subscriber of the service base (in this process, so that
its log can be read) drops each bad sample with one warning and goes on.
"""

from __future__ import annotations

import json
import logging
import signal
import threading

import pytest
import zenoh
from hypothesis import HealthCheck, find, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from samples import Samples  # tests/services/
from trained_models import small_models_env, wait_models_ready

from sensorimotor.service import messages
from sensorimotor.service.base import Service
from sensorimotor.service.config import local_settings
from sensorimotor.service.errors import InvalidMessageError

MAX_REQUEST = 256 * 1024
PSOM_ENV = {"SENSORIMOTOR_PSOM_MAX_NODES": "1000",
            "SENSORIMOTOR_PSOM_MAX_REQUEST_BYTES": str(MAX_REQUEST)}
QUERY = {"x": [None, None, None, 0.5, 0.1, 0.2]}
REPLY_SCHEMA = {"models": "model-list", "info": "model-info", "complete": "completion-reply",
                "complete-batch": "completion-batch-reply", "put": "model-put-reply",
                "delete": "model-delete-reply"}
MAX_ERROR_BYTES = 8 * 1024
EXAMPLES = 150


def json_bytes(value) -> bytes:
    return json.dumps(value, allow_nan=True).encode()


_scalars = (st.none() | st.booleans() | st.integers() | st.text(max_size=12)
            | st.floats(allow_nan=True, allow_infinity=True))
_json = st.recursive(_scalars, lambda inner: st.lists(inner, max_size=4)
                     | st.dictionaries(st.text(max_size=6), inner, max_size=4), max_leaves=20)
_fields = st.sampled_from(["x", "c", "s0", "n_starts", "given", "weights", "queries", "nodes",
                           "prototypes", "dims", "options"])

GARBAGE = st.one_of(
    st.just(b""),
    st.binary(max_size=300),                                            # not JSON
    st.text(max_size=100).map(lambda t: t.encode("utf-8", "surrogatepass")),
    _json.map(json_bytes),                                              # JSON, wrong shape
    st.dictionaries(_fields, _json, min_size=1, max_size=4).map(json_bytes),  # wrong types
    st.sampled_from([b"NaN", b'{"x":[NaN]}', b'{"x":[Infinity,1]}', b'{"x":[1e999]}',
                     b'{"given":{"x":-Infinity}}', b'{"x":[1e308, 1e308]}', b"\xff\xfe",
                     b'{"x":[' + b"9" * 400 + b"]}", b'{"x":[null]', b"{}", b"[]", b"null",
                     b'{"queries":[]}', b'{"nodes":[[]],"prototypes":[]}']),
    st.integers(50, 20_000).map(lambda n: b"[" * n + b"]" * n),         # deep nesting
    st.integers(50, 20_000).map(lambda n: b'{"x":' + b"[" * n + b"]" * n + b"}"),
    st.integers(1_000, 60_000).map(lambda n: json_bytes({"x": [0.5] * n})),   # huge arrays
    st.integers(10_001, 10_050).map(lambda n: json_bytes({"queries": [{"x": [1]}] * n})),
    st.integers(MAX_REQUEST + 1, MAX_REQUEST + 5_000).map(lambda n: b" " * n + b"{}"),
)
PARAMETERS = st.one_of(st.just(""), st.sampled_from(["a=1", ";;", "=", "origin=recorder",
                                                     "x=%ff;y"]),
                       st.text("abc=;&%_", max_size=20))


@pytest.fixture(scope="module")
def served(tmp_path_factory, new_system, tools):
    """Router, PSOM server and recorder of their own."""
    tmp = tmp_path_factory.mktemp("garbage")
    system = new_system(tmp, {"psom": PSOM_ENV})
    path = tmp / "garbage.mcap"
    try:
        system.start_router()
        system.start_psom()
        recorder = tools.spawn("serve", "recorder", str(path), *system.common())
        system.processes["recorder"] = recorder
        system.wait_alive("recorder", recorder)
        yield system, path
    finally:
        if "recorder" in system.processes:
            system.stop("recorder")
        system.close()


def ask(session: zenoh.Session, selector: str, payload: bytes | None,
        timeout: float = 10.0) -> tuple[str, bytes]:
    """One query; ('ok' | 'err', payload). No reply at all fails the test."""
    replies = list(session.get(selector, payload=payload, timeout=timeout))
    assert replies, f"no answer from {selector} within {timeout} s"
    reply = replies[0]
    if reply.ok is not None:
        return "ok", reply.ok.payload.to_bytes()
    return "err", reply.err.payload.to_bytes()


def check_answer(operation: str, kind: str, payload: bytes) -> None:
    """A valid reply of its schema, or a 4xx error message that is short and says why."""
    document = json.loads(payload)
    if kind == "ok":
        messages.validate(REPLY_SCHEMA[operation], document)
        return
    messages.validate("error", document)
    error = document["error"]
    assert 400 <= error["status"] < 500, error  # never internal_error for bad input
    assert error["code"] != "internal_error", error
    assert len(payload) <= MAX_ERROR_BYTES, f"{len(payload)}-byte error reply"
    assert "Traceback" not in error["message"]


def test_every_psom_queryable_answers_garbage_with_an_error_and_still_serves(served):
    system, _ = served
    keys = system.keys
    answered: list[str] = []

    @settings(max_examples=EXAMPLES, deadline=None, derandomize=True, database=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
    @given(garbage=GARBAGE, parameters=PARAMETERS,
           target=st.sampled_from(["models", "info", "complete", "complete-batch", "put",
                                   "delete", "wildcard", "unknown"]))
    def answers_garbage(garbage: bytes, parameters: str, target: str) -> None:
        operation, key = {
            "models": ("models", keys.psom_models()),
            "info": ("info", keys.psom_model_get("puma-position")),
            "complete": ("complete", keys.psom_complete("puma-position")),
            "complete-batch": ("complete-batch", keys.psom_complete_batch("puma-position")),
            "put": ("put", keys.psom_model_put("garbage-target")),
            "delete": ("delete", keys.psom_model_delete("garbage-target")),
            "wildcard": ("complete", keys.psom_any_model("complete")),
            "unknown": ("complete", keys.psom_complete("no-such-model")),
        }[target]
        selector = f"{key}?{parameters}" if parameters else key
        kind, payload = ask(system.session, selector, garbage)
        check_answer(operation, kind, payload)
        if target in ("wildcard", "unknown"):
            assert kind == "err"
        answered.append(target)

    answers_garbage()
    assert len(answered) >= EXAMPLES // 2, f"only {len(answered)} garbage queries drawn"
    # after the garbage: the same process, the same answers as before
    assert system.processes["psom"].poll() is None
    kind, payload = ask(system.session, system.keys.psom_complete("puma-position"),
                        json_bytes(QUERY))
    assert kind == "ok", payload
    reply = json.loads(payload)
    assert reply["x"][3:] == pytest.approx([0.5, 0.1, 0.2], abs=0.02)


def test_huge_payload_is_refused_unparsed_with_413(served):
    system, _ = served
    kind, payload = ask(system.session, system.keys.psom_complete("puma-position"),
                        json_bytes({"x": [0.5] * (MAX_REQUEST // 3)}))
    assert kind == "err"
    assert json.loads(payload)["error"]["code"] == "payload_too_large"


def test_overflowing_values_are_the_querys_fault_not_a_500(served):
    """A finite value like 1e167 made the completion overflow to NaN; the reply then broke
    its schema and came back as internal_error (found by the gateway fuzz)."""
    system, _ = served
    big = {"x": [None, None, None, 6.85e167, None, None]}
    for key, body in ((system.keys.psom_complete("puma-position"), big),
                      (system.keys.psom_complete_batch("puma-position"),
                       {"queries": [QUERY, big]})):
        kind, payload = ask(system.session, key, json_bytes(body))
        assert kind == "err", payload
        error = json.loads(payload)["error"]
        assert error["status"] == 422 and "overflow" in error["message"], error
    assert json.loads(ask(system.session, system.keys.psom_complete_batch("puma-position"),
                          json_bytes({"queries": [QUERY, big]}))[1])["error"]["where"] \
        == "queries[1]"


def publish_garbage(system, wheres: list[str], examples: int = 60) -> list[str]:
    """Hypothesis-drawn garbage put on ``<ns>/<where>`` for each drawn ``where``: the keys
    put to, in order (the caller then checks what the garbage did)."""
    published: list[str] = []

    @settings(max_examples=examples, deadline=None, derandomize=True, database=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
    @given(garbage=GARBAGE, where=st.sampled_from(wheres))
    def put(garbage: bytes, where: str) -> None:
        key = f"{system.namespace}/{where}"
        # BLOCK: a put's default (DROP) loses samples when a queue is full, as one of these
        # back-to-back samples of up to 300 kB would on a busy machine, and the recorder
        # test counts every one
        system.session.put(key, garbage, congestion_control=zenoh.CongestionControl.BLOCK)
        published.append(key)

    put()
    assert len(published) >= examples // 2, f"only {len(published)} garbage samples drawn"
    return published


def test_the_recorder_records_every_garbage_sample_and_writes_a_complete_file(served):
    system, path = served
    published = publish_garbage(system, ["garbage/a", "exchange/psom/complete", "gateway/http",
                                         "arm/left/joints/cmd"])
    # a valid exchange after the garbage: the recorder must still record it
    ask(system.session, system.keys.psom_complete("puma-position"), json_bytes(QUERY))
    assert system.processes["recorder"].poll() is None
    assert system.stop("recorder", signal.SIGTERM) == 0
    with open(path, "rb") as handle:
        reader = make_reader(handle)
        assert reader.get_summary() is not None  # the footer is there: the file is complete
        topics = [channel.topic for _, channel, _ in reader.iter_messages()]
    for where in ("garbage/a", "arm/left/joints/cmd"):
        key = f"{system.namespace}/{where}"
        assert published.count(key) > 0, f"no garbage drawn for {key}"
        assert topics.count(key) == published.count(key), key
    for where in ("exchange/psom/complete", "gateway/http"):
        key = f"{system.namespace}/{where}"
        assert published.count(key) > 0, f"no garbage drawn for {key}"
        assert topics.count(key) >= published.count(key), key
    complete = [t for t in topics if t == f"{system.namespace}/exchange/psom/complete"]
    assert len(complete) > published.count(f"{system.namespace}/exchange/psom/complete")


# -- the base's subscribers: bad samples dropped with one log line each ---------------------
class Listener(Service):
    """A subscriber with a schema, as the arm simulator's joint commands will have; its
    callback raises (a bug) on one particular valid message."""

    name = "garbage-listener"
    RAISE = {"x": [0.125]}

    def __init__(self, settings) -> None:
        super().__init__(settings)
        self.good: list = []
        self.seen = threading.Semaphore(0)

    def setup(self) -> None:
        self.subscribe(f"{self.keys.namespace}/listen", self.on_message,
                       schema="completion-request")

    def on_message(self, key: str, document) -> None:
        if document == self.RAISE:
            raise RuntimeError("a bug in the callback")
        self.good.append(document)
        self.seen.release()


class _Count(logging.Handler):
    def __init__(self, seen: threading.Semaphore) -> None:
        super().__init__(logging.WARNING)
        self.records: list[logging.LogRecord] = []
        self._seen = seen

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(record)
        self._seen.release()


@pytest.fixture(scope="module")
def listener(served):
    system, _ = served
    service = Listener(local_settings(system.endpoint, system.namespace))
    handler = _Count(service.seen)
    service.log.addHandler(handler)
    service.start()
    assert system.alive.wait_for(["garbage-listener"], 30)
    try:
        yield system, service, handler
    finally:
        service.stop()
        service.log.removeHandler(handler)


def _is_valid_sample(raw: bytes) -> bool:
    try:
        return messages.is_valid("completion-request", messages.loads(raw))
    except InvalidMessageError:
        return False


@settings(max_examples=EXAMPLES, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(garbage=GARBAGE)
def test_subscriber_drops_each_bad_sample_with_one_log_line(listener, garbage):
    system, service, handler = listener
    good, logged = len(service.good), len(handler.records)
    system.session.put(f"{system.namespace}/listen", garbage)
    assert service.seen.acquire(timeout=10), "the sample was neither delivered nor logged"
    if _is_valid_sample(garbage):
        assert len(service.good) == good + 1
    else:
        assert len(handler.records) == logged + 1
        assert "dropped a sample" in handler.records[-1].getMessage()


def test_subscriber_survives_a_raising_callback_and_keeps_delivering(listener):
    system, service, handler = listener
    logged, good = len(handler.records), len(service.good)
    system.session.put(f"{system.namespace}/listen", json_bytes(Listener.RAISE))
    assert service.seen.acquire(timeout=10)
    assert len(handler.records) == logged + 1
    assert "callback failed" in handler.records[-1].getMessage()
    system.session.put(f"{system.namespace}/listen", json_bytes({"x": [0.25]}))
    assert service.seen.acquire(timeout=10)
    assert service.good[good:] == [{"x": [0.25]}]


@pytest.mark.filterwarnings("ignore::hypothesis.errors.HypothesisWarning")
def test_the_garbage_strategy_draws_every_kind():
    """Each kind of garbage is really drawn (else the tests above would prove little)."""
    for kind in (lambda b: len(b) > MAX_REQUEST, lambda b: b.startswith(b"[[[[") and len(b) > 1000,
                 lambda b: b"NaN" in b or b"Infinity" in b, lambda b: b == b"",
                 lambda b: b.startswith(b'{"x": [0.5, 0.5'), lambda b: b'"queries"' in b):
        find(GARBAGE, kind, settings=settings(database=None, max_examples=2000))


# -- the arm simulator, vision and attention services ----------------------------------------
SENSORS = {"arm-sim": ("--camera-rate", "1", "--hand-rate", "1", "--state-rate", "2"),
           "vision": (), "attention": ()}
"""The cameras slow: their frames only show that the models are made (wait_models_ready)."""
SENSOR_REPLY_SCHEMA = {"arms": "arm-list", "info": "arm-info", "current": "arm-state",
                       "fk": "arm-fk-reply", "move": "arm-move-reply",
                       "objects": "scene-objects", "detect": "vision-objects",
                       "vision-latest": "vision-objects", "locate": "attention-locate-reply",
                       "attention-latest": "attention-locate-reply"}
HOME = [0.0, 0.7853981633974483, -3.141592653589793, 0.0, 0.7853981633974483, 0.0]


@pytest.fixture(scope="module")
def sensors(served, tools, tmp_path_factory):
    """The sensor services beside the PSOM server, their logs kept to look for tracebacks."""
    from sensorimotor_services import registry

    system, _ = served
    logs = tmp_path_factory.mktemp("sensor-logs")
    names = [n for n in SENSORS if n in registry.available()]
    if len(names) < len(SENSORS):
        pytest.skip(f"not installed yet: {sorted(set(SENSORS) - set(names))}")
    files = {}
    try:
        for name in names:
            files[name] = open(logs / f"{name}.log", "w")  # noqa: SIM115 - closed below
            process = tools.spawn("serve", name, *SENSORS[name], *system.common(),
                                  stderr=files[name], env=small_models_env(tmp_path_factory))
            system.processes[name] = process
            system.wait_alive(name, process)
        wait_models_ready(system)  # else a query while they train gets 503, not an error
        yield system, {n: logs / f"{n}.log" for n in names}
    finally:
        for name in names:
            if name in system.processes:
                system.stop(name)
        for handle in files.values():
            handle.close()


@settings(max_examples=EXAMPLES, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(garbage=GARBAGE, parameters=PARAMETERS, target=st.sampled_from(list(SENSOR_REPLY_SCHEMA)
                                                                       + ["unknown-arm"]))
def test_every_sensor_queryable_answers_garbage_with_an_error(sensors, garbage, parameters,
                                                              target):
    system, _ = sensors
    k = system.keys
    key = {"arms": k.arms(), "info": k.arm_op("puma", "info"),
           "current": k.arm_op("puma", "current"), "fk": k.arm_op("puma", "fk"),
           "move": k.arm_op("puma", "move"), "objects": k.scene_objects(),
           "detect": k.vision_detect(), "vision-latest": k.vision_latest("table"),
           "locate": k.attention_locate(), "attention-latest": k.attention_latest("hand"),
           "unknown-arm": k.arm_op("no-such-arm", "fk")}[target]
    selector = f"{key}?{parameters}" if parameters else key
    kind, payload = ask(system.session, selector, garbage, timeout=30)
    document = json.loads(payload)
    if kind == "ok":
        messages.validate(SENSOR_REPLY_SCHEMA[target], document)
        return
    messages.validate("error", document)
    error = document["error"]
    assert 400 <= error["status"] < 500 and error["code"] != "internal_error", error
    assert len(payload) <= MAX_ERROR_BYTES


def _joint_command_applies(system, target: list[float], timeout: float = 30.0) -> None:
    """Command the PUMA to ``target``; until its state stream (2/s) shows that target."""
    with Samples(system.session, system.keys.arm_state("puma")) as states:
        system.session.put(system.keys.arm_joint_command("puma"),
                           json_bytes({"joints": target}))
        states.wait(lambda s: s["target"] == pytest.approx(target, abs=1e-6), timeout)
    kind, payload = ask(system.session, system.keys.arm_op("puma", "current"), None)
    assert kind == "ok" and json.loads(payload)["target"] == pytest.approx(target, abs=1e-6)


def test_the_sensor_services_take_garbage_samples_and_still_serve(sensors):
    system, logs = sensors
    wheres = ["arm/puma/joints/cmd", "arm/redundant/joints/cmd", "camera/table/image",
              "camera/hand/image"]
    published = publish_garbage(system, wheres)
    for where in wheres:
        assert f"{system.namespace}/{where}" in published, f"no garbage drawn for {where}"
    # the joint command thread still runs: a valid command after the garbage applies
    _joint_command_applies(system, [round(j + 0.03, 6) for j in HOME])
    kind, payload = ask(system.session, system.keys.arm_op("puma", "fk"),
                        json_bytes({"joints": HOME}))
    assert kind == "ok", payload
    messages.validate("arm-fk-reply", json.loads(payload))
    kind, payload = ask(system.session, system.keys.arms(), None)
    assert kind == "ok" and json.loads(payload)["arms"]
    for target, key in (("detect", system.keys.vision_detect()),
                        ("locate", system.keys.attention_locate())):
        kind, payload = ask(system.session, key, b"{}")
        assert kind == "err" and json.loads(payload)["error"]["status"] == 422, (target, payload)
    for name in SENSORS:
        assert system.processes[name].poll() is None, f"{name} died"
        assert "Traceback" not in logs[name].read_text(), f"{name} logged a traceback"


# (arm-sim: a joint command nested too deeply used to end its command thread; fixed in
# services/arm_sim/service.py, which now echoes such a command as cut text)
@pytest.mark.parametrize("name", ["arm-sim", "vision", "attention"])
def test_no_sensor_service_logged_a_traceback_and_joint_commands_still_apply(sensors, name):
    system, logs = sensors
    if name == "arm-sim":
        _joint_command_applies(system, [round(j + 0.05, 6) for j in HOME])
    assert "Traceback" not in logs[name].read_text(), f"{name} logged a traceback"
