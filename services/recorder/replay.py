"""Replay a recording against running services and compare every answer.

:func:`replay` takes a :class:`~sensorimotor.recording.Recording`, makes a
:class:`~.plan.Plan` (what to re-send; see :mod:`.plan` for the rules), sends each
step (Zenoh query, HTTP request to the gateway, or input sample) in the recorded
order, and compares what comes back with the recording using
:func:`sensorimotor.recording.compare.compare` (numbers within rtol/atol,
everything else exact, time stamps and latencies compared for presence only). A
service that answers 503 where the recording has another answer (a fresh system still
loading or training a model) is asked again until the step's timeout.

Keys are moved from the recorded namespace to the target one, so a recording made
under ``sensorimotor`` replays against a test system under another namespace.
"""

from __future__ import annotations

import base64
import json
import threading
import time
from dataclasses import dataclass
from typing import Any

import httpx
import zenoh

from sensorimotor.recording import Recording
from sensorimotor.recording.compare import Tolerance, compare
from sensorimotor.recording.schemas import RAW_PAYLOAD
from sensorimotor.service.keys import Keys
from sensorimotor_services.recorder.plan import (
    DEFAULT_SKIPPED_PATHS,
    REPLAY_ORIGIN,
    Plan,
    Step,
    Via,
    make_plan,
)
from sensorimotor_services.recorder.report import Outcome, ReplayReport
from sensorimotor_services.recorder.topics import INPUT_TOPICS

JSON = zenoh.Encoding.APPLICATION_JSON
ZENOH_TIMEOUT = {"error": "Timeout"}
"""What a query that ran into its timeout gets: Zenoh's own error reply (not a service's)."""
UNAVAILABLE = 503
"""The status of a service that cannot answer yet (still loading or training its model)."""
RETRY_S = (0.25, 0.5, 1.0)
"""Pauses before asking again while a service is unavailable (the last one repeats)."""


@dataclass(frozen=True)
class ReplayOptions:
    """How to replay.

    Attributes
    ----------
    tolerance : Tolerance
    via : {"auto", "zenoh", "http"}
        Which exchanges to re-send (see :mod:`.plan`).
    gateway_url : str
    api_token : str or None
        Bearer token for a gateway that requires one.
    timeout : float
        Seconds to wait for each answer.
    inputs : tuple of str
        Key expressions (under the namespace) of stream inputs to publish again.
    speed : float
        Replay inputs at this multiple of the recorded pace (0: as fast as possible).
    settle : float
        Seconds to wait, after the last step, for the services' published answers.
    """

    tolerance: Tolerance = Tolerance()
    via: Via = "auto"
    gateway_url: str = "http://127.0.0.1:8000"
    api_token: str | None = None
    timeout: float = 30.0
    inputs: tuple[str, ...] = INPUT_TOPICS
    speed: float = 1.0
    settle: float = 5.0
    skip_paths: tuple[str, ...] = DEFAULT_SKIPPED_PATHS


def replay(recording: Recording, session: zenoh.Session, *, namespace: str | None = None,
           options: ReplayOptions | None = None, source: str = "") -> ReplayReport:
    """Replay ``recording`` against the services reachable through ``session``."""
    options = options or ReplayOptions()
    plan = make_plan(recording, via=options.via, inputs=options.inputs,
                     skip_paths=options.skip_paths)
    target = namespace or plan.namespace
    report = ReplayReport(source or ", ".join(map(str, recording.paths)), options.tolerance,
                          skipped=list(plan.skipped))
    runner = _Runner(session, plan, target, options)
    report.warnings += runner.check_models(recording)
    try:
        report.outcomes += runner.run()
    finally:
        runner.close()
    return report


class _Runner:
    def __init__(self, session: zenoh.Session, plan: Plan, namespace: str,
                 options: ReplayOptions) -> None:
        self.session = session
        self.plan = plan
        self.namespace = namespace
        self.options = options
        headers = {"authorization": f"Bearer {options.api_token}"} if options.api_token else {}
        self.http = httpx.Client(base_url=options.gateway_url, timeout=options.timeout,
                                 headers=headers)
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._outputs: dict[str, list[bytes]] = {t: [] for t in plan.outputs}
        self._arrived = threading.Condition()
        self._subscriber = None
        if plan.outputs:
            self._subscriber = session.declare_subscriber(f"{namespace}/**", self._on_output)

    def close(self) -> None:
        if self._subscriber is not None:
            self._subscriber.undeclare()
        for publisher in self._publishers.values():
            publisher.undeclare()
        self.http.close()

    def key(self, recorded: str) -> str:
        """A recorded key moved to the target namespace."""
        old = self.plan.namespace + "/"
        return self.namespace + "/" + recorded[len(old):] if recorded.startswith(old) else recorded

    # -- running ------------------------------------------------------------------------
    def run(self) -> list[Outcome]:
        outcomes = []
        inputs = [s for s in self.plan.steps if s.kind == "input"]
        clock = _Pacer(inputs[0].start_ns if inputs else 0, self.options.speed)
        for step in self.plan.steps:
            if step.kind in ("http", "zenoh"):
                outcomes.append(self._exchange(step))
            else:
                clock.wait_until(step.start_ns)
                self._publish(step)
        if self.plan.outputs:
            outcomes += self._compare_outputs()
        return outcomes

    def _exchange(self, step: Step) -> Outcome:
        """Send ``step`` again; while the answer is 503 where the recording's was not (a
        service of a system just started still loads or trains its model), ask again
        until ``timeout``: the recording did not wait for the model, a fresh system must."""
        send = self._http if step.kind == "http" else self._zenoh
        started = time.monotonic()
        outcome, attempts = send(step), 0
        while outcome.unavailable and time.monotonic() - started < self.options.timeout:
            time.sleep(RETRY_S[min(attempts, len(RETRY_S) - 1)])
            outcome, attempts = send(step), attempts + 1
        if attempts:
            outcome.detail = (outcome.detail + " " if outcome.detail else "") + (
                f"(asked {attempts + 1} times over {time.monotonic() - started:.1f} s: the "
                "service answered 503 while it was starting)")
        return outcome

    def _zenoh(self, step: Step) -> Outcome:
        d = step.document
        request = d.get("request")
        payload = (None if request is None else
                   request.encode() if isinstance(request, str) else _dumps(request))
        selector = self.key(d["key"]) + (f"?{d['parameters']}" if d.get("parameters") else "")
        started = time.monotonic()
        replies = self.session.get(selector, payload=payload, encoding=JSON,
                                   timeout=self.options.timeout)
        got: dict[str, Any] | None = None
        for reply in replies:
            if got is None:
                ok = reply.ok
                raw = ok.payload.to_bytes() if ok is not None else reply.err.payload.to_bytes()
                got = {"reply" if ok is not None else "error": _loads(raw)}
        if got is None or got == ZENOH_TIMEOUT:
            return Outcome(step.label, "zenoh", "error", detail=self._no_reply(
                selector, d.get("service", ""), got is None, time.monotonic() - started),
                log_time=step.message.log_time)
        recorded = {"reply": d["reply"]} if "reply" in d else {"error": d.get("error")}
        return self._outcome(step, recorded, got)

    def _no_reply(self, selector: str, service: str, ended: bool, waited: float) -> str:
        """Why a query got no answer: it ended without any reply (Zenoh ends a query that
        no queryable matches early, not at its timeout), or it ran into the timeout."""
        timeout = self.options.timeout
        if ended:
            return (f"the query {selector} ended after {waited:.1f} s without a reply, "
                    f"before the {timeout:g} s timeout: no queryable answers it; is the "
                    f"{service} service running in namespace {self.namespace}?")
        return (f"no reply to {selector} within the {timeout:g} s timeout: the {service} "
                "service answers too slowly or is stuck (--timeout S waits longer)")

    def _http(self, step: Step) -> Outcome:
        d = step.document
        body = d.get("request_body")
        content = (None if body is None else body.encode() if isinstance(body, str)
                   else _dumps(body))
        headers = {"content-type": "application/json"} if content is not None else {}
        url = d["path"] + (f"?{d['query']}" if d.get("query") else "")
        try:
            response = self.http.request(d["method"], url, content=content, headers=headers)
        except httpx.HTTPError as exc:
            return Outcome(step.label, "http", "error", detail=(
                f"{type(exc).__name__} from the gateway at {self.options.gateway_url}: {exc} "
                "(is it running? use --gateway URL or --start)"), log_time=step.message.log_time)
        got = {"status": response.status_code, "body": _loads(response.content)}
        recorded = {"status": d["status"], "body": d.get("reply_body")}
        return self._outcome(step, recorded, got)

    def _outcome(self, step: Step, recorded: Any, got: Any) -> Outcome:
        differences = compare(recorded, got, self.options.tolerance)
        unavailable = _status(got) == UNAVAILABLE != _status(recorded)
        return Outcome(step.label, step.kind, "differ" if differences else "match",
                       differences, log_time=step.message.log_time, unavailable=unavailable)

    # -- streams ------------------------------------------------------------------------
    def _publish(self, step: Step) -> None:
        key = self.key(step.topic)
        payload, encoding = step.message.data, "application/json"
        if step.message.schema_name == RAW_PAYLOAD.name:
            wrapped = json.loads(payload)
            payload, encoding = base64.b64decode(wrapped["data"]), wrapped["encoding"]
        if key not in self._publishers:
            self._publishers[key] = self.session.declare_publisher(
                key, congestion_control=zenoh.CongestionControl.BLOCK,
                reliability=zenoh.Reliability.RELIABLE)
        self._publishers[key].put(payload, encoding=zenoh.Encoding(encoding))

    def _on_output(self, sample: zenoh.Sample) -> None:
        recorded = self.plan.namespace + str(sample.key_expr)[len(self.namespace):]
        if recorded in self._outputs:
            with self._arrived:
                self._outputs[recorded].append(sample.payload.to_bytes())
                self._arrived.notify_all()

    def _compare_outputs(self) -> list[Outcome]:
        def complete() -> bool:
            return all(len(self._outputs[t]) >= len(m) for t, m in self.plan.outputs.items())
        with self._arrived:
            self._arrived.wait_for(complete, self.options.settle)
            received = {t: list(v) for t, v in self._outputs.items()}
        outcomes = []
        for topic, recorded in self.plan.outputs.items():
            expected = [m.decoded() for m in recorded]
            got = [_loads(raw) for raw in received[topic]]
            label = f"stream {topic} ({len(expected)} recorded messages)"
            differences = compare(expected, got, self.options.tolerance)
            detail = (f"{len(got)} published in answer" if len(got) != len(expected) else "")
            outcomes.append(Outcome(label, "stream", "differ" if differences else "match",
                                    differences, detail, recorded[0].log_time))
        return outcomes

    # -- models -------------------------------------------------------------------------
    def check_models(self, recording: Recording) -> list[str]:
        """Warnings for models whose content hash differs from the recorded one."""
        recorded = recording.metadata.get("models")
        if not recorded:
            return []
        key = f"{Keys(self.namespace).psom_models()}?{REPLAY_ORIGIN}"
        served: dict[str, str] | None = None
        try:
            for reply in self.session.get(key, timeout=min(self.options.timeout, 5.0)):
                if reply.ok is not None:
                    doc = _loads(reply.ok.payload.to_bytes())
                    served = {m["name"]: m["content_hash"] for m in doc.get("models", [])}
        except (zenoh.ZError, KeyError, TypeError, AttributeError) as exc:
            return [f"could not list the served models to check their hashes: {exc}"]
        if served is None:  # no PSOM server answered: say so, not "every model is gone"
            return [f"could not list the served models to check their hashes: nobody "
                    f"answered {key.split('?')[0]} (is the psom service running in "
                    f"namespace {self.namespace}?)"]
        warnings = []
        for name, digest in sorted(recorded.items()):
            if name not in served:
                warnings.append(f"model {name} of the recording is not served now")
            elif served[name] != digest:
                warnings.append(f"model {name} changed since the recording "
                                f"({digest[:19]}... then, {served[name][:19]}... now)")
        return warnings


class _Pacer:
    """Sleeps so that inputs go out at ``speed`` times their recorded pace (0: no pacing)."""

    def __init__(self, first_ns: int, speed: float) -> None:
        self.first_ns = first_ns
        self.speed = speed
        self.started = time.monotonic()

    def wait_until(self, recorded_ns: int) -> None:
        if self.speed <= 0:
            return
        due = self.started + (recorded_ns - self.first_ns) / 1e9 / self.speed
        delay = due - time.monotonic()
        if delay > 0:
            time.sleep(delay)  # pacing, not waiting for an event


def _dumps(document: Any) -> bytes:
    return json.dumps(document, separators=(",", ":")).encode()


def _loads(raw: bytes) -> Any:
    if not raw:
        return None
    try:
        return json.loads(raw)
    except (UnicodeDecodeError, json.JSONDecodeError):
        return raw.decode("utf-8", "replace")


def _status(answer: Any) -> int | None:
    """The HTTP status of an answer: ``{"status": ...}`` (HTTP), or of the service error in
    ``{"error": {"error": {"status": ...}}}`` (a Zenoh error reply); None for a success."""
    if not isinstance(answer, dict):
        return None
    if "status" in answer:
        return answer["status"]
    error = answer.get("error")
    while isinstance(error, dict) and "status" not in error:
        error = error.get("error")
    return error.get("status") if isinstance(error, dict) else None
