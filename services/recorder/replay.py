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
import sys
import threading
import time
from dataclasses import dataclass
from typing import Any

import httpx
import zenoh
from tqdm import tqdm

from sensorimotor.recording import Recording
from sensorimotor.recording.compare import Tolerance, compare
from sensorimotor.recording.recovery import lost_in_recovery
from sensorimotor.recording.schemas import RAW_PAYLOAD
from sensorimotor.service.client import AliveServices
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
NOT_READY = "not_ready"
"""The error code of a service that runs but is still making its model (503)."""
RETRY_S = (0.25, 0.5, 1.0)
"""Pauses before asking again while a service is not ready (the last one repeats)."""
SERVICES_CHECK_S = 2.0
"""How long to wait for the liveliness of the services a recording needs (only a service
that is really missing makes the replay wait this long)."""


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
    progress: bool = False
    """A progress bar (standard error) over the steps."""


def replay(recording: Recording, session: zenoh.Session, *, namespace: str | None = None,
           options: ReplayOptions | None = None, source: str = "") -> ReplayReport:
    """Replay ``recording`` against the services reachable through ``session``."""
    options = options or ReplayOptions()
    plan = make_plan(recording, via=options.via, inputs=options.inputs,
                     skip_paths=options.skip_paths)
    target = namespace or plan.namespace
    report = ReplayReport(source or ", ".join(map(str, recording.paths)), options.tolerance,
                          skipped=list(plan.skipped),
                          damaged=recording.damaged)
    runner = _Runner(session, plan, target, options)
    lost = lost_in_recovery(recording.metadata)
    if lost:
        report.warnings.append(f"{lost}: what they held is not in the recording and is not "
                               "replayed")
    report.warnings += runner.check_services() + runner.check_models(recording)
    if options.progress:  # someone watches: say it now, not only in the report at the end
        for warning in report.warnings:
            tqdm.write(f"warning: {warning}", file=sys.stderr)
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
        for step in tqdm(self.plan.steps, desc="replay", unit="step", leave=False,
                         disable=not self.options.progress):
            if step.kind in ("http", "zenoh"):
                outcomes.append(self._exchange(step))
            else:
                clock.wait_until(step.start_ns)
                self._publish(step)
        if self.plan.outputs:
            outcomes += self._compare_outputs()
        return outcomes

    def _exchange(self, step: Step) -> Outcome:
        """Send ``step`` again; while the answer is ``not_ready`` where the recording's was
        not (a service of a system just started still loads or trains its model), ask
        again until ``timeout``: the recording did not wait for the model, a fresh system
        must. A service that is not running (503 ``service_unavailable``) is not waited for."""
        send = self._http if step.kind == "http" else self._zenoh
        started = time.monotonic()
        outcome, attempts = send(step), 0
        while outcome.not_ready and time.monotonic() - started < self.options.timeout:
            time.sleep(RETRY_S[min(attempts, len(RETRY_S) - 1)])
            outcome, attempts = send(step), attempts + 1
        outcome.seconds = time.monotonic() - started
        if attempts:
            outcome.detail = (outcome.detail + " " if outcome.detail else "") + (
                f"(asked {attempts + 1} times over {outcome.seconds:.1f} s: the "
                "service answered not_ready while it made its model)")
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
        content, headers = _request_of(d)
        url = d["path"] + (f"?{d['query']}" if d.get("query") else "")
        try:
            response = self.http.request(d["method"], url, content=content, headers=headers)
        except httpx.HTTPError as exc:
            return Outcome(step.label, "http", "error", detail=(
                f"{type(exc).__name__} from the gateway at {self.options.gateway_url}: {exc} "
                "(is it running? use --gateway URL or --start)"), log_time=step.message.log_time)
        got = {"status": response.status_code, "body": _loads(response.content)}
        recorded = {"status": d["status"], "body": d.get("reply_body")}
        outcome = self._outcome(step, recorded, got)
        if response.status_code == 401 != d["status"]:
            outcome.detail = ("the gateway wants an API token: set SENSORIMOTOR_API_TOKEN to "
                              "the one it was started with" if not self.options.api_token else
                              "the gateway refused SENSORIMOTOR_API_TOKEN: is it the one it "
                              "was started with?")
        return outcome

    def _outcome(self, step: Step, recorded: Any, got: Any) -> Outcome:
        differences = compare(recorded, got, self.options.tolerance)
        not_ready = _error_code(got) == NOT_READY != _error_code(recorded)
        return Outcome(step.label, step.kind, "differ" if differences else "match",
                       differences, log_time=step.message.log_time, not_ready=not_ready)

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
    def check_services(self) -> list[str]:
        """A warning naming the services the steps need that hold no liveliness token in
        the namespace (their exchanges will fail: better said before than after)."""
        needed = {_service_of(step) for step in self.plan.steps} - {None}
        if not needed:
            return []
        # A liveliness subscriber with history, not one get: its history query and the live
        # declarations together see a token even when one query misses it (a full CI run
        # once warned about a PSOM server that then answered every exchange).
        try:
            with AliveServices(self.session, Keys(self.namespace)) as services:
                services.wait_for(sorted(needed), SERVICES_CHECK_S)
                alive = set(services.names())
        except zenoh.ZError as exc:
            return [f"could not look for the services the recording needs: {exc}"]
        missing = sorted(needed - alive)
        if not missing:
            return []
        return [f"the recording has exchanges with {', '.join(missing)}, which "
                f"{'is' if len(missing) == 1 else 'are'} not running in namespace "
                f"{self.namespace}: those exchanges will fail (start "
                f"{'it' if len(missing) == 1 else 'them'}, or replay --start)"]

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


def _request_of(d: dict[str, Any]) -> tuple[bytes | None, dict[str, str]]:
    """The body and headers to send again for the recorded HTTP exchange ``d``: exactly
    what was sent, by its ``request_encoding`` and ``content_type`` (recordings older
    than those fields: a string body as text, anything else as JSON, JSON content type)."""
    body, encoding = d.get("request_body"), d.get("request_encoding")
    if encoding is None:  # an older recording
        content = (None if body is None else body.encode() if isinstance(body, str)
                   else _dumps(body))
        return content, {"content-type": "application/json"} if content is not None else {}
    content = {"json": lambda: _dumps(body), "text": lambda: body.encode(),
               "base64": lambda: base64.b64decode(body)}.get(encoding, lambda: None)()
    content_type = d.get("content_type")
    return content, {"content-type": content_type} if content_type is not None else {}


HTTP_SERVICES = {"models": "psom", "arms": "arm-sim", "vision": "vision",
                 "attention": "attention"}
"""The service behind each gateway route family (``/v1/<family>/...``)."""


def _service_of(step: Step) -> str | None:
    """The service a replayed step needs (an HTTP step: the gateway's, or the gateway)."""
    if step.kind == "zenoh":
        return step.document.get("service") or step.topic.rsplit("/", 2)[-2]
    if step.kind == "http":
        parts = step.document.get("path", "").strip("/").split("/")
        return HTTP_SERVICES.get(parts[1]) if len(parts) > 1 and parts[0] == "v1" else "gateway"
    return None


def _error_code(answer: Any) -> str | None:
    """The service error code of an answer: of ``{"body": {"error": {...}}}`` (HTTP) or
    ``{"error": {"error": {...}}}`` (a Zenoh error reply); None for a success."""
    error = answer.get("body") if isinstance(answer, dict) and "status" in answer else answer
    while isinstance(error, dict) and "code" not in error:
        error = error.get("error")
    return error.get("code") if isinstance(error, dict) else None
