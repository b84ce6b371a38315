"""What a replay re-sends, in which order, and what it leaves out (and why).

A recording holds three kinds of things a replay can act on:

- Zenoh exchanges (``<ns>/exchange/<service>/<operation>``): the request is queried
  again on the recorded key and the reply compared with the recorded one;
- gateway HTTP exchanges (``<ns>/gateway/http``): the request is sent again to the
  gateway and status and body compared;
- inputs of published streams (topics named by ``--input``, or
  :data:`~sensorimotor_services.recorder.topics.INPUT_TOPICS`): published again, and
  what the services publish in answer (every other stream topic) compared.

Rules for what is left out, each reported:

1. The recorder's own queries and replay's (selector parameter ``origin=recorder`` or
   ``origin=replay``: what a tool asked about the system, not what its users did).
2. A Zenoh exchange the gateway made while serving a recorded HTTP exchange:
   replaying the HTTP exchange sends it again. The gateway's queries carry
   ``origin=gateway;request=<id>`` and its HTTP exchanges their ``request_id``, which
   pairs them exactly. Recordings made before the gateway sent ids are paired by
   time instead (the Zenoh request and reply lie inside the HTTP exchange's time
   window, its request body is the HTTP body, the model is the one in the path; one
   HTTP exchange claims at most one Zenoh exchange). With
   ``via="zenoh"`` every Zenoh exchange is replayed and no HTTP one; with ``via="http"``
   only HTTP exchanges.
3. HTTP paths whose answer is not a computation (:data:`DEFAULT_SKIPPED_PATHS`:
   health, docs, the OpenAPI document).
4. HTTP exchanges the gateway refused before it read their body (401 without a valid
   token, 408, 413; ``request_encoding`` ``unread``): the recording has no body to send.
5. Reads of live state (:data:`LIVE_STATE_PATHS`, :data:`LIVE_STATE_OPERATIONS`: the
   newest frame's detections or fingertips, an arm's current state): the answer is
   whatever the streams held when it was asked (another frame, another simulation
   time), so no replay could match it.

Steps run in the order of their request times (input samples: their log times).
"""

from __future__ import annotations

import fnmatch
from dataclasses import dataclass, field
from typing import Any, Literal

import zenoh

from sensorimotor.recording import RecordedMessage, Recording
from sensorimotor.service.keys import Keys

Kind = Literal["zenoh", "http", "input"]
Via = Literal["auto", "zenoh", "http"]

DEFAULT_SKIPPED_PATHS: tuple[str, ...] = ("/healthz", "/docs*", "/redoc*", "/openapi.json")
LIVE_STATE_PATHS: tuple[str, ...] = ("/v1/vision/*/objects", "/v1/attention/*/latest",
                                     "/v1/arms/*/state")
"""Gateway paths that read live state (rule 5 of the module documentation)."""
LIVE_STATE_OPERATIONS: tuple[tuple[str, str], ...] = (
    ("vision", "latest"), ("attention", "latest"), ("arm-sim", "current"))
"""(service, operation) of the Zenoh queryables that read live state (rule 5)."""
LIVE_STATE = "a read of live state (the newest frame's result, an arm's current state): " \
             "its answer depends on when it is asked"
RECORDER_ORIGIN = "origin=recorder"
"""The selector parameter of the recorder's own queries."""
REPLAY_ORIGIN = "origin=replay"
"""The selector parameter of replay's own queries."""
TOOL_PARAMETERS = {RECORDER_ORIGIN: "the recorder's own query",
                   REPLAY_ORIGIN: "a query of an earlier replay"}
"""Selector parameters that mark the tools' own queries (never replayed)."""


@dataclass
class Step:
    """One recorded event to re-send.

    ``number`` is its position among the recording's exchanges and inputs (1-based, in
    request order): the number reports use to name it.
    """

    number: int
    kind: Kind
    topic: str
    document: Any
    start_ns: int
    message: RecordedMessage

    @property
    def label(self) -> str:
        d = self.document
        if self.kind == "http":
            query = f"?{d['query']}" if d.get("query") else ""
            return f"exchange #{self.number} HTTP {d['method']} {d['path']}{query}"
        if self.kind == "zenoh":
            params = f"?{d['parameters']}" if d.get("parameters") else ""
            return f"exchange #{self.number} Zenoh {d['key']}{params}"
        return f"input #{self.number} {self.topic}"


@dataclass
class Plan:
    """The steps of a replay, what was left out, and the stream topics to compare."""

    steps: list[Step]
    skipped: list[tuple[str, str]] = field(default_factory=list)
    outputs: dict[str, list[RecordedMessage]] = field(default_factory=dict)
    namespace: str = ""


def recorded_namespace(recording: Recording) -> str:
    """The namespace the recording was made in (metadata, else the topics' first chunk)."""
    config = recording.metadata.get("configuration", {})
    if config.get("namespace"):
        return config["namespace"]
    topics = recording.topics()
    return topics[0].split("/", 1)[0] if topics else "sensorimotor"


def make_plan(recording: Recording, *, via: Via = "auto", inputs: tuple[str, ...] = (),
              skip_paths: tuple[str, ...] = DEFAULT_SKIPPED_PATHS) -> Plan:
    """Choose and order the steps of a replay (see the module documentation)."""
    namespace = recorded_namespace(recording)
    keys = Keys(namespace)
    http_topic = keys.http_exchange()
    exchange_prefix = keys.exchange_any()[:-2]
    candidates: list[Step] = []
    outputs: dict[str, list[RecordedMessage]] = {}
    malformed: list[tuple[str, str]] = []
    for message in recording.messages:
        kind = ("http" if message.topic == http_topic else
                "zenoh" if message.topic.startswith(exchange_prefix) else None)
        if kind is not None:
            doc = message.decoded()
            try:
                candidates.append(Step(0, kind, message.topic, doc,
                                       _ns(doc["request_time"]), message))
            except (KeyError, TypeError):
                malformed.append((f"message {message.topic} #{message.sequence}",
                                  "not an exchange (no request_time)"))
        elif _matches(message.topic, namespace, inputs):
            candidates.append(Step(0, "input", message.topic, message.data,
                                   message.log_time, message))
        else:
            outputs.setdefault(message.topic, []).append(message)
    candidates.sort(key=lambda s: (s.start_ns, s.message.log_time))
    for number, step in enumerate(candidates, start=1):
        step.number = number
    plan = Plan([], malformed, namespace=namespace,
                outputs=outputs if _has_inputs(candidates) else {})
    inner = _inner_zenoh_exchanges(candidates, keys) if via == "auto" else {}
    for step in candidates:
        reason = _skip_reason(step, via, inner, skip_paths)
        if reason:
            plan.skipped.append((step.label, reason))
        else:
            plan.steps.append(step)
    return plan


def _skip_reason(step: Step, via: Via, inner: dict[int, Step],
                 skip_paths: tuple[str, ...]) -> str:
    if step.kind == "zenoh":
        for parameter in (step.document.get("parameters") or "").split(";"):
            if parameter in TOOL_PARAMETERS:
                return TOOL_PARAMETERS[parameter]
        if via == "http":
            return "Zenoh exchange (replaying HTTP only)"
        if tuple(step.topic.rsplit("/", 2)[-2:]) in LIVE_STATE_OPERATIONS:
            return LIVE_STATE
        if step.number in inner:
            return f"made by the gateway for {inner[step.number].label}, which is replayed"
    elif step.kind == "http":
        if via == "zenoh":
            return "HTTP exchange (replaying Zenoh only)"
        path = step.document["path"]
        if any(fnmatch.fnmatchcase(path, p) for p in skip_paths):
            return "not a computation (health, docs)"
        if step.document.get("request_encoding") == "unread":
            return (f"refused ({step.document.get('status')}) before its body was read: the "
                    "recording has no body to send again")
        if any(fnmatch.fnmatchcase(path, p) for p in LIVE_STATE_PATHS):
            return LIVE_STATE
    return ""


def _inner_zenoh_exchanges(steps: list[Step], keys: Keys) -> dict[int, Step]:
    """Zenoh exchange number -> the HTTP exchange during which the gateway made it."""
    claimed: dict[int, Step] = {}
    zenoh_steps = [s for s in steps if s.kind == "zenoh"]
    by_id: dict[str, list[Step]] = {}
    for z in zenoh_steps:
        request_id = _parameter(z.document.get("parameters") or "", "request")
        if request_id is not None:
            by_id.setdefault(request_id, []).append(z)
    for http in (s for s in steps if s.kind == "http"):
        request_id = http.document.get("request_id")
        if request_id is not None:
            for z in by_id.get(request_id, []):
                claimed[z.number] = http
            continue
        start, end = _ns(http.document["request_time"]), _ns(http.document["reply_time"])
        model = _model_of_path(http.document["path"])
        for z in zenoh_steps:
            d = z.document
            if (z.number not in claimed and start <= _ns(d["request_time"])
                    and _ns(d["reply_time"]) <= end
                    and _parameter(d.get("parameters") or "", "request") is None
                    and d.get("request") == http.document.get("request_body")
                    and (model is None or d.get("model") in (model, None))):
                claimed[z.number] = http
                break
    return claimed


def _parameter(parameters: str, name: str) -> str | None:
    """The value of ``name`` in selector parameters ``a=1;b=2`` (None if absent)."""
    for part in parameters.split(";"):
        key, sep, value = part.partition("=")
        if sep and key == name:
            return value
    return None


def _model_of_path(path: str) -> str | None:
    parts = path.strip("/").split("/")
    return parts[2] if len(parts) >= 3 and parts[:2] == ["v1", "models"] else None


def unmatched_inputs(recording: Recording, patterns: tuple[str, ...]) -> list[str]:
    """The input patterns (``replay --input``) that no topic of the recording matches."""
    namespace = recorded_namespace(recording)
    topics = recording.topics()
    return [p for p in patterns if not any(_matches(t, namespace, (p,)) for t in topics)]


def _matches(topic: str, namespace: str, patterns: tuple[str, ...]) -> bool:
    key = zenoh.KeyExpr(topic)
    return any(zenoh.KeyExpr(f"{namespace}/{p}").includes(key) for p in patterns)


def _has_inputs(steps: list[Step]) -> bool:
    return any(s.kind == "input" for s in steps)


def _ns(stamp: dict[str, int]) -> int:
    return int(stamp["sec"]) * 1_000_000_000 + int(stamp["nsec"])
