"""Replay regression: the golden recordings replay clean against a fresh system; an edited
reply makes replay exit 1 and name that exchange; streams are replayed and their answers
compared; ``up --record`` writes what replay needs."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path

import httpx
import jsonschema
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from sensorimotor.recording import RecordingWriter, open_recording, time_msg
from sensorimotor.recording.compare import Tolerance
from sensorimotor.service.base import Service
from sensorimotor.service.client import query
from sensorimotor.service.config import ZenohSettings, open_session, remote_settings
from sensorimotor_services.recorder.golden import (
    expected_records,
    golden_files,
    recorded_services,
)
from sensorimotor_services.recorder.plan import make_plan
from sensorimotor_services.recorder.replay import ReplayOptions, replay
from sensorimotor_services.recorder.system import LocalSystem
from tests.services.conftest import run_cli

ROOT = Path(__file__).resolve().parents[2]
GOLDEN = sorted(golden_files(ROOT / "recordings"))
# Goldens recorded with more services than the fresh system below runs (the reach demo's)
# replay in tests/services/test_reach_demo.py against a system that has them.
FRESH_SERVICES = {"psom", "gateway", "recorder"}
GOLDEN_FRESH = [p for p in GOLDEN if (recorded_services(p) or FRESH_SERVICES) <= FRESH_SERVICES]


@pytest.fixture(scope="module")
def fresh(new_system, tmp_path_factory):
    """A system with built-in models only (the goldens were made against one)."""
    system = new_system(tmp_path_factory.mktemp("replay"))
    try:
        system.start_router()
        system.start_psom()
        system.start_gateway()
        yield system
    finally:
        system.close()


def run_replay(system, path: Path, **options):
    return replay(open_recording(path), system.session, namespace=system.namespace,
                  options=ReplayOptions(gateway_url=system.url, **options), source=str(path))


cli = run_cli


def test_there_are_golden_recordings_with_their_records():
    assert {p.stem for p in GOLDEN} >= {"psom-http", "psom-zenoh", "psom-models-http"}
    for path in GOLDEN:
        listed = json.loads(path.with_suffix(".json").read_text())["messages"]
        with open(path, "rb") as stream:  # the mcap library's reader, not ours
            read = [{"topic": c.topic, "schema": s.name, "sequence": m.sequence,
                     "log_time": m.log_time, "publish_time": m.publish_time,
                     "message": json.loads(m.data)}
                    for s, c, m in make_reader(stream).iter_messages(log_time_order=False)]
        assert read == listed, f"{path.name} and its .json disagree: regenerate both"
        with open(path, "rb") as stream:
            for schema, _, message in make_reader(stream).iter_messages():
                doc = json.loads(schema.data)
                jsonschema.validators.validator_for(doc)(doc).validate(json.loads(message.data))
        assert expected_records(path)["messages"] == listed


@pytest.mark.parametrize("path", GOLDEN_FRESH, ids=lambda p: p.stem)
def test_golden_recording_replays_clean(fresh, path):
    report = run_replay(fresh, path)
    assert report.exit_code() == 0, report.format()
    plan = make_plan(open_recording(path))
    assert len(report.outcomes) == len(plan.steps) >= 6
    assert not report.warnings, report.warnings  # the built-in models are the recorded ones


def edit_one_reply(source: Path, target: Path) -> str:
    """Copy ``source`` with x[3] of the second HTTP completion reply changed; its path."""
    with open(source, "rb") as stream:
        reader = make_reader(stream)
        triples = list(reader.iter_messages(log_time_order=False))
        metadata = list(reader.iter_metadata())
    edited_path, seen = None, 0
    with open(target, "wb") as out:
        writer = Writer(out)
        writer.start()
        for record in metadata:
            writer.add_metadata(record.name, record.metadata)
        schemas, channels = {}, {}
        for schema, channel, message in triples:
            if schema.id not in schemas:
                schemas[schema.id] = writer.register_schema(schema.name, schema.encoding,
                                                            schema.data)
            if channel.id not in channels:
                channels[channel.id] = writer.register_channel(
                    channel.topic, channel.message_encoding, schemas[schema.id])
            data = message.data
            doc = json.loads(data)
            if channel.topic.endswith("/gateway/http") and doc["path"].endswith("/complete") \
                    and doc["status"] == 200:
                seen += 1
                if seen == 2:
                    doc["reply_body"]["x"][3] += 0.01
                    edited_path = doc["path"]
                    data = json.dumps(doc).encode()
            writer.add_message(channels[channel.id], log_time=message.log_time, data=data,
                               publish_time=message.publish_time, sequence=message.sequence)
        writer.finish()
    assert edited_path is not None
    return edited_path


def test_an_edited_reply_fails_replay_and_is_named(fresh, tmp_path):
    copy = tmp_path / "edited.mcap"
    path = edit_one_reply(ROOT / "recordings" / "psom-http.mcap", copy)
    report_path, junit_path = tmp_path / "report.json", tmp_path / "junit" / "replay.xml"
    run = cli("replay", str(copy), "--gateway", fresh.url, "--connect", fresh.endpoint,
              "--namespace", fresh.namespace, "--json", str(report_path),
              "--junit", str(junit_path))
    assert run.returncode == 1, run.stdout + run.stderr
    report = json.loads(report_path.read_text())
    differing = [o for o in report["outcomes"] if o["status"] != "match"]
    assert len(differing) == 1 and report["matched"] == report["replayed"] - 1
    label = differing[0]["label"]
    assert label.endswith(f"HTTP POST {path}") and label in run.stdout
    assert [d["path"] for d in differing[0]["differences"]] == ["$.body.x[3]"]
    assert "$.body.x[3]" in run.stdout
    # the same in JUnit XML, for a CI system's test view: the one failure, named
    suite = ET.parse(junit_path).getroot().find("testsuite")
    assert int(suite.get("tests")) >= report["replayed"] and suite.get("failures") == "1"
    [failed] = [case for case in suite if case.find("failure") is not None]
    assert failed.get("name") == label and "$.body.x[3]" in failed.find("failure").text
    # the same file is clean with a tolerance that covers the edit
    loose = run_replay(fresh, copy, tolerance=Tolerance(atol=0.02))
    assert loose.exit_code() == 0


def test_a_damaged_recording_fails_replay_even_where_the_rest_matches(fresh, tmp_path):
    """A chunk that does not decompress is skipped; the exchanges left all match, but the
    replay cannot vouch for the lost ones: exit 1, saying why."""
    source = ROOT / "recordings" / "psom-http.mcap"
    with open(source, "rb") as stream:
        chunk = make_reader(stream).get_summary().chunk_indexes[0]
    data = bytearray(source.read_bytes())
    data[chunk.chunk_start_offset + 9 + 24 + 4 + 8 + 8 + 20] ^= 0xFF  # inside its zstd data
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    report_path, junit_path = tmp_path / "report.json", tmp_path / "replay.xml"
    run = cli("replay", str(damaged), "--gateway", fresh.url, "--connect", fresh.endpoint,
              "--namespace", fresh.namespace, "--json", str(report_path),
              "--junit", str(junit_path))
    assert run.returncode == 1, run.stdout + run.stderr
    assert "is damaged: 1 corrupt chunk(s) skipped" in run.stdout
    report = json.loads(report_path.read_text())
    assert report["matched"] == report["replayed"]  # what is left matches; the file does not
    assert not report["ok"] and "1 corrupt chunk(s)" in report["damaged"][0]["problem"]
    suite = ET.parse(junit_path).getroot().find("testsuite")
    assert suite.get("failures") == "0" and suite.get("errors") == "1"
    # recovered, the file is whole; its replay passes but says what the recovery dropped
    run = cli("recordings", "recover", str(damaged))
    assert run.returncode == 0, run.stderr
    run = cli("replay", str(tmp_path / "damaged.recovered.mcap"), "--gateway", fresh.url,
              "--connect", fresh.endpoint, "--namespace", fresh.namespace)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "warning: recovered from damaged.mcap: 1 corrupt chunk(s) skipped" in run.stdout
    assert "nothing answers" not in run.stderr  # the fresh system's router does


def test_a_replay_that_reaches_no_router_says_so_at_once():
    run = cli("replay", str(ROOT / "recordings" / "psom-zenoh.mcap"), "--connect",
              "tcp/127.0.0.1:1", "--timeout", "1")
    assert run.returncode == 1
    assert "warning: nothing answers at tcp/127.0.0.1:1" in run.stderr


def test_replay_start_runs_its_own_system():
    run = cli("replay", str(ROOT / "recordings" / "psom-zenoh.mcap"), "--start")
    assert run.returncode == 0, run.stdout + run.stderr
    assert "0 differ" in run.stdout


class Doubler(Service):
    """A toy stream service: ``<ns>/test/in`` {"v"} -> ``<ns>/test/out`` {"double"}."""

    name = "doubler"

    def setup(self) -> None:
        self.subscribe(f"{self.keys.namespace}/test/in", self.on_input)

    def on_input(self, _key: str, doc: dict) -> None:
        self.publish(f"{self.keys.namespace}/test/out",
                     {"double": 2 * doc["v"], "stamp": time_msg(doc["t"])})


def stream_recording(path: Path, values: list[float], *, wrong_at: int | None = None) -> None:
    t0 = 1_800_000_000_000_000_000
    with RecordingWriter(path, metadata={"configuration": {"namespace": "recorded"}}) as w:
        for i, v in enumerate(values):
            t = t0 + i * 1_000_000
            w.write_json("recorded/test/in", {"v": v, "t": t}, log_time=t)
            double = 2 * v + (1.0 if i == wrong_at else 0.0)
            w.write_json("recorded/test/out", {"double": double, "stamp": time_msg(t + 9)},
                         log_time=t + 500_000)


def test_streams_are_replayed_and_their_answers_compared(fresh, tmp_path):
    doubler = Doubler(ZenohSettings(mode="client", connect=(fresh.endpoint,),
                                    namespace=fresh.namespace))
    values = [0.5 * i for i in range(12)]
    good, bad = tmp_path / "good.mcap", tmp_path / "bad.mcap"
    stream_recording(good, values)
    stream_recording(bad, values, wrong_at=4)
    with doubler:
        fresh.wait_alive("doubler", None)
        options = {"inputs": ("test/in",), "speed": 0, "settle": 10.0}
        clean = run_replay(fresh, good, **options)
        assert clean.exit_code() == 0, clean.format()
        assert [o.kind for o in clean.outcomes] == ["stream"]
        failed = run_replay(fresh, bad, **options)
    assert failed.exit_code() == 1
    (outcome,) = failed.outcomes
    assert "stream recorded/test/out" in outcome.label
    assert [d.path for d in outcome.differences] == ["$[4].double"]


def test_up_record_writes_what_replay_needs(fresh, tmp_path):
    path = tmp_path / "session.mcap"
    with LocalSystem("sensorimotor", record=path) as system:
        httpx.post(f"{system.gateway_url}/v1/models/puma-position/complete",
                   json={"x": [None, None, None, 0.5, 0.1, 0.2]}, timeout=60)
        with open_session(remote_settings(system.endpoint, "sensorimotor")) as session:
            reply = query(session, "sensorimotor/psom/puma-ik/complete",
                          {"given": {"x": 0.6579, "y": -0.0197, "z": -0.0314}}, timeout=60)
        assert len(reply["x"]) == 15
    recording = open_recording(path, require_complete=True)
    topics = [m.topic for m in recording.messages]
    assert topics.count("sensorimotor/gateway/http") == 1
    assert topics.count("sensorimotor/exchange/psom/complete") == 2
    assert set(recording.metadata["models"]) >= {"puma-ik", "puma-position", "redundant-arm"}
    assert json.loads(recording.metadata["configuration"]["system"])["record"] == str(path)
    report = run_replay(fresh, path)
    assert report.exit_code() == 0 and len(report.outcomes) == 2, report.format(verbose=True)


def test_plan_leaves_out_the_recorders_gateways_and_health_exchanges(tmp_path):
    def exchange(key, start, end, request, parameters="", model=None):
        return {"service": "psom", "operation": "complete", "key": key,
                "parameters": parameters, "model": model, "request": request, "reply": {},
                "request_time": time_msg(start), "reply_time": time_msg(end),
                "latency_ms": (end - start) / 1e6}

    def http(method, path, start, end, body=None):
        return {"method": method, "path": path, "query": "", "status": 200,
                "request_body": body, "reply_body": {}, "request_time": time_msg(start),
                "reply_time": time_msg(end), "latency_ms": (end - start) / 1e6}

    path = tmp_path / "plan.mcap"
    body = {"x": [1, None]}
    with RecordingWriter(path, metadata={"configuration": {"namespace": "ns"}}) as w:
        w.write_json("ns/exchange/psom/models", exchange("ns/psom/models", 1, 2, None,
                                                         "origin=recorder"), log_time=2)
        w.write_json("ns/exchange/psom/complete",
                     exchange("ns/psom/m/complete", 20, 30, body, model="m"), log_time=30)
        w.write_json("ns/gateway/http", http("POST", "/v1/models/m/complete", 10, 40, body),
                     log_time=40)
        w.write_json("ns/exchange/psom/complete",  # concurrent, but a different request
                     exchange("ns/psom/m/complete", 21, 31, {"x": [2, None]}, model="m"),
                     log_time=31)
        w.write_json("ns/gateway/http", http("GET", "/healthz", 50, 60), log_time=60)
        w.write_json("ns/exchange/psom/models", exchange("ns/psom/models", 70, 71, None,
                                                         "origin=replay"), log_time=71)
        for i, live in enumerate(("/v1/vision/table/objects", "/v1/attention/hand/latest",
                                  "/v1/arms/puma/state")):  # exchanges #7-9
            w.write_json("ns/gateway/http", http("GET", live, 80 + i, 81 + i), log_time=81 + i)
        for i, key in enumerate(("vision/table/latest", "attention/hand/latest",
                                 "arm/puma/current")):  # exchanges #10-12
            topic = {"vision": "vision/latest", "attention": "attention/latest",
                     "arm": "arm-sim/current"}[key.split("/")[0]]
            w.write_json(f"ns/exchange/{topic}", exchange(f"ns/{key}", 90 + i, 91 + i, None),
                         log_time=91 + i)
    recording = open_recording(path)
    auto = make_plan(recording)
    assert [s.label for s in auto.steps] == [
        "exchange #2 HTTP POST /v1/models/m/complete", "exchange #4 Zenoh ns/psom/m/complete"]
    reasons = dict(auto.skipped)
    assert reasons["exchange #1 Zenoh ns/psom/models?origin=recorder"] == \
        "the recorder's own query"
    assert "made by the gateway for exchange #2" in reasons["exchange #3 Zenoh ns/psom/m/complete"]
    assert "not a computation" in reasons["exchange #5 HTTP GET /healthz"]
    assert reasons["exchange #6 Zenoh ns/psom/models?origin=replay"] == \
        "a query of an earlier replay"
    live = [label for label, reason in auto.skipped if reason.startswith("a read of live state")]
    assert live == ["exchange #7 HTTP GET /v1/vision/table/objects",
                    "exchange #8 HTTP GET /v1/attention/hand/latest",
                    "exchange #9 HTTP GET /v1/arms/puma/state",
                    "exchange #10 Zenoh ns/vision/table/latest",
                    "exchange #11 Zenoh ns/attention/hand/latest",
                    "exchange #12 Zenoh ns/arm/puma/current"]
    assert [s.number for s in make_plan(recording, via="zenoh").steps] == [3, 4]
    assert [s.number for s in make_plan(recording, via="http").steps] == [2]


def test_plan_pairs_gateway_queries_by_request_id_even_when_times_overlap(tmp_path):
    def exchange(start, end, parameters):
        return {"service": "psom", "operation": "complete", "key": "ns/psom/m/complete",
                "parameters": parameters, "model": "m", "request": {"x": [1, None]},
                "reply": {}, "request_time": time_msg(start), "reply_time": time_msg(end),
                "latency_ms": (end - start) / 1e6}

    def http(start, end, request_id):
        return {"method": "POST", "path": "/v1/models/m/complete", "query": "", "status": 200,
                "request_body": {"x": [1, None]}, "reply_body": {},
                "request_time": time_msg(start), "reply_time": time_msg(end),
                "latency_ms": (end - start) / 1e6, "request_id": request_id}

    path = tmp_path / "ids.mcap"
    with RecordingWriter(path, metadata={"configuration": {"namespace": "ns"}}) as w:
        # two identical HTTP requests in flight at once: times and bodies cannot tell
        # which Zenoh exchange belongs to which; the ids can (b's query came first)
        w.write_json("ns/exchange/psom/complete", exchange(12, 20, "origin=gateway;request=b"),
                     log_time=20)
        w.write_json("ns/exchange/psom/complete", exchange(13, 21, "origin=gateway;request=a"),
                     log_time=21)
        w.write_json("ns/gateway/http", http(10, 30, "a"), log_time=30)
        w.write_json("ns/gateway/http", http(11, 31, "b"), log_time=31)
        # a gateway query whose HTTP exchange is not in the recording is replayed itself
        w.write_json("ns/exchange/psom/complete", exchange(40, 41, "origin=gateway;request=c"),
                     log_time=41)
    plan = make_plan(open_recording(path))
    reasons = dict(plan.skipped)
    assert [s.label for s in plan.steps] == [
        "exchange #1 HTTP POST /v1/models/m/complete",
        "exchange #2 HTTP POST /v1/models/m/complete",
        "exchange #5 Zenoh ns/psom/m/complete?origin=gateway;request=c"]
    assert "for exchange #2 " in reasons["exchange #3 Zenoh ns/psom/m/complete?origin=gateway;"
                                         "request=b"] + " "
    assert "for exchange #1 " in reasons["exchange #4 Zenoh ns/psom/m/complete?origin=gateway;"
                                         "request=a"] + " "


def test_a_request_id_is_read_from_the_selector_parameters_by_its_whole_name():
    from sensorimotor_services.recorder.plan import _parameter

    assert _parameter("origin=gateway;request=b", "request") == "b"
    assert _parameter("request=", "request") == ""  # present, empty
    # a bare name has no value, a longer name is another parameter: neither is an id
    assert _parameter("request;origin=gateway", "request") is None
    assert _parameter("requests=b;xrequest=c", "request") is None
    assert _parameter("", "request") is None


def test_a_query_nothing_serves_is_said_to_have_ended_early_not_timed_out(tmp_path):
    def exchange(start, end):
        return {"service": "psom", "operation": "complete", "key": "ns/psom/m/complete",
                "parameters": "", "model": "m", "request": {"x": [1, None]}, "reply": {},
                "request_time": time_msg(start), "reply_time": time_msg(end),
                "latency_ms": (end - start) / 1e6}

    path = tmp_path / "lonely.mcap"
    with RecordingWriter(path, metadata={"configuration": {"namespace": "ns"}}) as w:
        w.write_json("ns/exchange/psom/complete", exchange(10, 20), log_time=20)
    alone = ZenohSettings(mode="peer", connect=(), namespace="nobody-here")
    with open_session(alone) as session:
        report = replay(open_recording(path), session, namespace="nobody-here",
                        options=ReplayOptions(timeout=30, via="zenoh"))
    [outcome] = report.outcomes
    assert outcome.status == "error"
    assert "the query nobody-here/psom/m/complete ended after" in outcome.detail
    assert "without a reply, before the 30 s timeout: no queryable answers it" in outcome.detail
    assert "within" not in outcome.detail


def test_a_query_left_unanswered_is_said_to_have_timed_out(tmp_path):
    path = tmp_path / "held.mcap"
    with RecordingWriter(path, metadata={"configuration": {"namespace": "ns"}}) as w:
        w.write_json("ns/exchange/psom/complete", {
            "service": "psom", "operation": "complete", "key": "ns/psom/m/complete",
            "parameters": "", "model": "m", "request": {"x": [1]}, "reply": {},
            "request_time": time_msg(10), "reply_time": time_msg(20), "latency_ms": 0},
            log_time=20)
    held = []  # queries kept open without a reply, until the timeout ends them
    alone = ZenohSettings(mode="peer", connect=(), namespace="holder")
    with open_session(alone) as session:
        queryable = session.declare_queryable("holder/psom/m/complete", held.append)
        report = replay(open_recording(path), session, namespace="holder",
                        options=ReplayOptions(timeout=1, via="zenoh"))
        queryable.undeclare()
        held.clear()
    [outcome] = report.outcomes
    assert held == [] and outcome.status == "error"
    assert "no reply to holder/psom/m/complete within the 1 s timeout" in outcome.detail
    assert "ended" not in outcome.detail


def test_without_a_psom_server_the_model_check_says_so_not_that_every_model_is_gone(fresh):
    from sensorimotor_services.recorder.plan import make_plan as plan_of
    from sensorimotor_services.recorder.replay import _Runner

    recording = open_recording(ROOT / "recordings" / "psom-http.mcap")
    assert recording.metadata.get("models")  # the golden lists its models' hashes
    runner = _Runner(fresh.session, plan_of(recording), "nobody-here",
                     ReplayOptions(timeout=1.0))
    try:
        [warning] = runner.check_models(recording)
    finally:
        runner.close()
    assert "could not list the served models" in warning and "nobody-here" in warning


def _exchange_recording(path: Path, recorded: dict) -> None:
    """One Zenoh exchange of ``ns/psom/m/complete`` whose answer was ``recorded``."""
    with RecordingWriter(path, metadata={"configuration": {"namespace": "ns"}}) as w:
        w.write_json("ns/exchange/psom/complete", {
            "service": "psom", "operation": "complete", "key": "ns/psom/m/complete",
            "parameters": "", "model": "m", "request": {"x": [1, None]}, **recorded,
            "request_time": time_msg(10), "reply_time": time_msg(20), "latency_ms": 0},
            log_time=20)


def _replay_against(path: Path, namespace: str, answers, timeout: float):
    """Replay ``path`` against a queryable that gives ``answers(n)`` to its n-th query
    (("ok" | "err", document)); returns the outcome and how many queries came."""
    asked = []  # counts only: a query object kept alive would hold its query open

    def answer(q):
        asked.append(1)
        kind, doc = answers(len(asked))
        payload = json.dumps(doc).encode()
        if kind == "ok":
            q.reply(q.key_expr, payload)
        else:
            q.reply_err(payload)

    alone = ZenohSettings(mode="peer", connect=(), namespace=namespace)
    with open_session(alone) as session:
        queryable = session.declare_queryable(f"{namespace}/psom/m/complete", answer)
        report = replay(open_recording(path), session, namespace=namespace,
                        options=ReplayOptions(timeout=timeout, via="zenoh"))
        queryable.undeclare()
    [outcome] = report.outcomes
    return outcome, len(asked)


STARTING = {"error": {"code": "not_ready", "status": 503, "where": None,
                      "message": "the psom service is still loading its models"}}
NOT_RUNNING = {"error": {"code": "service_unavailable", "status": 503, "where": None,
                         "message": "the psom service is not running"}}


def test_a_service_still_starting_is_asked_again_until_it_answers(tmp_path):
    path = tmp_path / "starting.mcap"
    _exchange_recording(path, {"reply": {"x": [1, 2]}})
    outcome, asked = _replay_against(
        path, "starting", lambda n: ("err", STARTING) if n <= 2 else ("ok", {"x": [1, 2]}),
        timeout=30)
    assert outcome.status == "match" and asked == 3, outcome
    assert "asked 3 times" in outcome.detail and "not_ready while it made" in outcome.detail


def test_a_recorded_503_is_compared_not_waited_out(tmp_path):
    path = tmp_path / "was-503.mcap"
    _exchange_recording(path, {"error": STARTING})
    outcome, asked = _replay_against(path, "was-503", lambda n: ("err", STARTING), timeout=30)
    assert outcome.status == "match" and asked == 1 and outcome.detail == ""


def test_a_service_that_stays_unavailable_is_given_up_after_the_timeout(tmp_path):
    path = tmp_path / "never.mcap"
    _exchange_recording(path, {"reply": {"x": [1, 2]}})
    outcome, asked = _replay_against(path, "never", lambda n: ("err", STARTING), timeout=1.0)
    assert outcome.status == "differ" and asked >= 2  # 0.25 + 0.5 s of pauses fit in 1 s
    assert f"asked {asked} times" in outcome.detail


def test_a_service_that_is_not_running_is_not_waited_for(tmp_path):
    path = tmp_path / "gone.mcap"
    _exchange_recording(path, {"reply": {"x": [1, 2]}})
    outcome, asked = _replay_against(path, "gone", lambda n: ("err", NOT_RUNNING), timeout=30)
    assert outcome.status == "differ" and asked == 1 and outcome.detail == ""


def test_replay_start_takes_the_recorded_up_options():
    from sensorimotor_services.cli.replay import _recorded_up_options
    from sensorimotor_services.recorder.system import recorded_up_options

    system = {"command": "up", "services": "psom,gateway,recorder,arm-sim,attention",
              "hand_rate": 2.0, "camera_rate": None, "objects": "duck,mug", "scene_seed": 3,
              "port": 8000, "record": "run.mcap"}
    metadata = {"configuration": {"system": json.dumps(system)}}
    assert recorded_up_options(metadata) == [
        "--services", "psom,gateway,arm-sim,attention", "--objects", "duck,mug",
        "--scene-seed", "3", "--hand-rate", "2.0"]
    assert recorded_up_options({"configuration": {"system": "{}"}}) == []  # 'record' alone
    assert recorded_up_options({"configuration": {"system": "not json"}}) == []
    assert recorded_up_options({}) == []

    class Recording:
        pass

    recording = Recording()
    recording.metadata = metadata
    assert _recorded_up_options(recording, "psom,gateway")[:2] == ["--objects", "duck,mug"]


def test_replay_start_leaves_out_empty_up_options_and_keeps_zero():
    from sensorimotor_services.recorder.system import recorded_up_options

    system = {"command": "up", "services": "recorder", "objects": "", "scene_seed": 0,
              "camera_rate": 0.0}
    assert recorded_up_options({"configuration": {"system": system}}) == [
        "--scene-seed", "0", "--camera-rate", "0.0"]


def test_services_the_recording_needs_but_nobody_runs_are_named_before_replaying(fresh,
                                                                                 tmp_path):
    path = tmp_path / "arms.mcap"
    with RecordingWriter(path, metadata={"configuration": {"namespace": "ns"}}) as w:
        w.write_json("ns/gateway/http", {
            "method": "GET", "path": "/v1/arms", "query": "", "status": 200,
            "request_body": None, "reply_body": {}, "request_time": time_msg(10),
            "reply_time": time_msg(20), "latency_ms": 0}, log_time=20)
        w.write_json("ns/exchange/psom/models", {
            "service": "psom", "operation": "models", "key": "ns/psom/models",
            "parameters": "", "request": None, "reply": {}, "request_time": time_msg(30),
            "reply_time": time_msg(40), "latency_ms": 0}, log_time=40)
    report = run_replay(fresh, path, timeout=2.0)
    service_warnings = [w for w in report.warnings if "not running" in w]
    assert len(service_warnings) == 1, report.warnings
    assert "exchanges with arm-sim, which is not running" in service_warnings[0]
    assert "psom" not in service_warnings[0]  # it runs in the fresh system


def test_replay_usage_errors_are_refused_before_anything_runs(tmp_path):
    golden = str(ROOT / "recordings" / "reach-demo.mcap")
    run = cli("replay", golden, "--input", "sensorimotor/camera/*/image")
    assert run.returncode == 2 and "matches no stream of the recording" in run.stderr
    assert "camera/table/image" in run.stderr  # the streams it has, to choose from
    run = cli("replay", golden, "--gateway", "notaurl")
    assert run.returncode == 2 and "not an http(s) URL" in run.stderr
    blocker = tmp_path / "file"
    blocker.write_text("")
    run = cli("replay", golden, "--json", str(blocker / "report.json"))
    assert run.returncode == 2 and "cannot use" in run.stderr
    assert "replayed" not in run.stdout
    run = cli("replay", golden, "--junit", str(blocker / "replay.xml"))
    assert run.returncode == 2 and "cannot use" in run.stderr
    assert "replayed" not in run.stdout


def test_replay_start_of_a_recording_with_nothing_to_replay_starts_nothing(tmp_path):
    path = tmp_path / "streams.mcap"
    stream_recording(path, [1.0, 2.0])
    run = cli("replay", str(path), "--start")
    assert run.returncode == 1, run.stdout + run.stderr  # nothing checked is no pass
    assert "nothing to replay in this recording" in run.stdout
    assert "starting the system" not in run.stderr


ODD_BODIES = [  # (content type, body): each is answered differently, and must replay so
    ("text/plain", b'{"given": {"x": 0.5}}'),
    ("application/json", b"null"),
    ("application/json", b""),
    ("application/json", b'"hello"'),
    ("application/json", b'\xff\xfe{"given": 1}'),
    (None, b'{"given": {"x": 0.6579, "y": -0.0197, "z": -0.0314}}'),
    ("application/json", b'{"given": {"x": 0.6579, "y": -0.0197, "z": -0.0314}}'),
]


def test_request_bodies_and_content_types_replay_as_they_were_sent(fresh, tmp_path):
    path = tmp_path / "bodies.mcap"
    url = "/v1/models/puma-position/complete"
    with LocalSystem("sensorimotor", services="psom,gateway,recorder", record=path) as system:
        with httpx.Client(base_url=system.gateway_url, timeout=60) as http:
            statuses = []
            for content_type, body in ODD_BODIES:
                headers = {"content-type": content_type} if content_type else {}
                statuses.append(http.post(url, content=body, headers=headers).status_code)
            big = http.post(url, content=b" " * 3_000_000,
                            headers={"content-type": "application/json"})
    assert statuses == [415, 422, 422, 422, 422, 415, 200] and big.status_code == 413
    recording = open_recording(path, require_complete=True)
    http_docs = [m.decoded() for m in recording.messages if m.topic.endswith("/gateway/http")]
    assert [d["request_encoding"] for d in http_docs] == [
        "json", "json", "none", "json", "base64", "json", "json", "unread"]
    assert [d["content_type"] for d in http_docs][:2] == ["text/plain", "application/json"]
    report = run_replay(fresh, path)
    assert report.exit_code() == 0 and len(report.outcomes) == len(ODD_BODIES), \
        report.format(verbose=True)
    assert any("refused (413) before its body was read" in reason
               for _, reason in report.skipped), report.skipped


def test_recordings_older_than_request_encoding_are_sent_as_before():
    from sensorimotor_services.recorder.replay import _request_of

    assert _request_of({"request_body": {"x": [1]}}) == (
        b'{"x":[1]}', {"content-type": "application/json"})
    assert _request_of({"request_body": "not json"}) == (
        b"not json", {"content-type": "application/json"})
    assert _request_of({"request_body": None}) == (None, {})
    # and the new ones exactly as sent
    assert _request_of({"request_body": "aGk=", "request_encoding": "base64",
                        "content_type": None}) == (b"hi", {})
    assert _request_of({"request_body": "hello", "request_encoding": "json",
                        "content_type": "text/plain"}) == (b'"hello"',
                                                           {"content-type": "text/plain"})


class _PacingClock:
    """Stands in for the replay module's ``time``: sleeps advance a clock, and are kept."""

    def __init__(self) -> None:
        self.now = 100.0
        self.sleeps: list[float] = []

    def monotonic(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.sleeps.append(seconds)
        self.now += seconds


@pytest.mark.parametrize("speed, sleeps", [(1.0, [0.1, 0.15]), (2.0, [0.05, 0.075]),
                                           (0.0, [])])
def test_inputs_go_out_at_the_recorded_pace_times_speed(tmp_path, monkeypatch, speed, sleeps):
    """Paced from the first input (not from the epoch, nor from an exchange), at ``speed``
    times the recorded pace; speed 0 does not wait."""
    from sensorimotor_services.recorder import replay as replay_module

    path = tmp_path / "paced.mcap"
    t0 = 1_800_000_000_000_000_000
    with RecordingWriter(path, metadata={"configuration": {"namespace": "recorded"}}) as w:
        for i, dt in enumerate((0, 100_000_000, 250_000_000)):
            w.write_json("recorded/test/in", {"v": i, "t": t0 + dt}, log_time=t0 + dt)
    clock = _PacingClock()
    monkeypatch.setattr(replay_module, "time", clock)
    alone = ZenohSettings(mode="peer", connect=(), namespace="paced")
    with open_session(alone) as session:
        report = replay(open_recording(path), session, namespace="paced",
                        options=ReplayOptions(inputs=("test/in",), speed=speed, settle=0.1))
    assert report.outcomes == [] and report.warnings == []
    assert clock.sleeps == pytest.approx(sleeps)


def test_with_a_progress_bar_the_warnings_are_said_at_once_on_standard_error(tmp_path,
                                                                             capsys):
    path = tmp_path / "saved.mcap"
    with RecordingWriter(path, metadata={"configuration": {"namespace": "ns"},
                                         "recovered": {"from": "x.mcap", "corrupt_chunks": "2",
                                                       "lost_bytes": "0"}}) as w:
        w.write_json("ns/other", {"v": 1}, log_time=1)
    alone = ZenohSettings(mode="peer", connect=(), namespace="told")
    with open_session(alone) as session:
        for progress in (False, True):
            report = replay(open_recording(path), session, namespace="told",
                            options=ReplayOptions(progress=progress))
            [warning] = report.warnings
            assert warning.startswith("recovered from x.mcap: 2 corrupt chunk(s) skipped")
            out, err = capsys.readouterr()
            assert out == ""
            assert err.startswith(f"warning: {warning}\n") if progress else err == ""


def test_a_stream_nobody_answers_differs_and_says_how_many_came(tmp_path):
    path = tmp_path / "unanswered.mcap"
    stream_recording(path, [1.0])
    alone = ZenohSettings(mode="peer", connect=(), namespace="unanswered")
    with open_session(alone) as session:
        report = replay(open_recording(path), session, namespace="unanswered",
                        options=ReplayOptions(inputs=("test/in",), speed=0, settle=0.2))
    [outcome] = report.outcomes
    assert report.exit_code() == 1
    assert (outcome.label, outcome.status, outcome.detail) == (
        "stream recorded/test/out (1 recorded messages)", "differ", "0 published in answer")
    assert outcome.log_time == 1_800_000_000_000_000_000 + 500_000  # the recorded answer's
    assert [d.reason for d in outcome.differences] == ["array length 1 became 0"]


def test_plan_pairs_an_old_recordings_gateway_query_by_window_body_and_model(tmp_path):
    """Without request ids a Zenoh exchange is the gateway's when it lies inside the HTTP
    exchange (its ends included), has its body and the model of its path; one HTTP exchange
    claims one Zenoh exchange at most."""
    body = {"x": [1, None]}

    def exchange(start, end, model):
        return {"service": "psom", "operation": "complete", "key": f"ns/psom/{model}/complete",
                "parameters": "", "model": model, "request": body, "reply": {},
                "request_time": time_msg(start), "reply_time": time_msg(end),
                "latency_ms": (end - start) / 1e6}

    path = tmp_path / "window.mcap"
    with RecordingWriter(path, metadata={"configuration": {"namespace": "ns"}}) as w:
        w.write_json("ns/gateway/http", {
            "method": "POST", "path": "/v1/models/m/complete", "query": "", "status": 200,
            "request_body": body, "reply_body": {}, "request_time": time_msg(10),
            "reply_time": time_msg(40), "latency_ms": 3e-5}, log_time=40)
        w.write_json("ns/exchange/psom/complete", exchange(12, 30, "other"), log_time=30)
        w.write_json("ns/exchange/psom/complete", exchange(15, 40, "m"), log_time=41)
        w.write_json("ns/exchange/psom/complete", exchange(16, 39, "m"), log_time=39)
    plan = make_plan(open_recording(path))
    assert [s.number for s in plan.steps] == [1, 2, 4]  # the other model's, and a second one
    assert plan.skipped == [("exchange #3 Zenoh ns/psom/m/complete", "made by the gateway for "
                             "exchange #1 HTTP POST /v1/models/m/complete, which is replayed")]
    assert plan.outputs == {}  # no inputs replayed: no stream to compare


def test_plan_of_a_recording_without_its_namespace_takes_the_topics(tmp_path):
    path = tmp_path / "bare.mcap"
    with RecordingWriter(path) as w:
        w.write_json("lab/exchange/psom/models", {
            "service": "psom", "operation": "models", "key": "lab/psom/models",
            "parameters": "", "model": None, "request": None, "reply": {},
            "request_time": time_msg(1), "reply_time": time_msg(2), "latency_ms": 0.0},
            log_time=2)
        w.write_json("lab/camera/table/image", {"i": 0}, log_time=3)
        w.write_json("lab/vision/table/objects", {"i": 0}, log_time=4)
    recording = open_recording(path)
    plan = make_plan(recording)
    assert plan.namespace == "lab" and [s.kind for s in plan.steps] == ["zenoh"]
    assert plan.outputs == {}
    with_input = make_plan(recording, inputs=("camera/*/image",))
    assert [s.kind for s in with_input.steps] == ["zenoh", "input"]
    assert list(with_input.outputs) == ["lab/vision/table/objects"]
