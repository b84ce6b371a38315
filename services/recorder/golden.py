"""The golden recordings in ``recordings/``: fixed sets of requests, recorded by a fresh system.

``sensorimotor recordings golden [--out recordings]`` starts ``sensorimotor up --record``
on free ports with a new models folder (built-in models only) for each set below,
sends the set's requests in order (over HTTP through the gateway, or straight over
Zenoh), stops the system (which finishes the file), checks that every exchange is
in the file, and writes ``NAME.mcap`` and, beside it, ``NAME.json``: the records the
file holds (topic, schema, times, sequence, message), in the manner of the golden
files of foxglove/mcap. The test suite replays every ``recordings/*.mcap`` on each
run: a change that alters any answer fails until the recordings are made again.
"""

from __future__ import annotations

import json
import math
import tempfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx

from sensorimotor.recording import open_recording
from sensorimotor.recording.errors import RecordingError
from sensorimotor.service.client import query
from sensorimotor.service.config import open_session, remote_settings
from sensorimotor.service.errors import ServiceError
from sensorimotor.service.keys import DEFAULT_NAMESPACE, Keys
from sensorimotor_services.demos.reach import Constraint, ReachDemo, ReachOptions
from sensorimotor_services.recorder.system import LocalSystem, recorded_system

NAMESPACE = DEFAULT_NAMESPACE


@dataclass(frozen=True)
class Http:
    """One HTTP request to the gateway."""

    method: str
    path: str
    body: Any = None


@dataclass(frozen=True)
class Zenoh:
    """One query straight over Zenoh; ``key`` builds the key from the namespace's keys."""

    key: Callable[[Keys], str]
    body: Any = None


@dataclass(frozen=True)
class Demo:
    """A run of ``sensorimotor demo reach`` with ``options`` (its exchanges are the set)."""

    options: ReachOptions


# A reachable PUMA hand position (the one the README's curl uses).
PUMA = {"x": 0.6579, "y": -0.0197, "z": -0.0314}


def _square_model(scale: float) -> dict[str, Any]:
    """A 3x3 PSOM of the plane map (u, v) -> (u, v, scale * u * v)."""
    nodes = [[0.0, 0.5, 1.0], [0.0, 0.5, 1.0]]
    return {"nodes": nodes, "dims": ["u", "v", "w"],
            "prototypes": [[u, v, scale * u * v] for u in nodes[0] for v in nodes[1]]}


def _ring_targets(n: int) -> list[dict[str, Any]]:
    """``n`` positional puma-position queries (x, y, z given) on a small circle."""
    return [{"x": [None, None, None, 0.55 + 0.05 * math.cos(2 * math.pi * i / n),
                   0.05 * math.sin(2 * math.pi * i / n), 0.05]} for i in range(n)]


SETS: dict[str, list[Http | Zenoh]] = {
    "psom-http": [
        Http("POST", "/v1/models/puma-ik/complete", {"given": PUMA}),
        Http("POST", "/v1/models/puma-position/complete",
             {"x": [None, None, None, 0.5, 0.1, 0.2]}),
        Http("POST", "/v1/models/puma-position/complete",
             {"x": [0.1, -0.3, 0.2, None, None, None]}),
        Http("POST", "/v1/models/redundant-arm/complete",
             {"given": {"x": 0.4, "y": 0.1, "z": 0.6, "joint_variance": 0.0},
              "weights": {"joint_variance": 0.01}}),
        Http("POST", "/v1/models/puma-position/complete-batch", {"queries": _ring_targets(5)}),
        Http("GET", "/v1/models/puma-ik"),
        Http("POST", "/v1/models/no-such-model/complete", {"x": [0.1]}),
        Http("POST", "/v1/models/puma-position/complete", {"x": [0.1, 0.2]}),
        Http("POST", "/v1/models/puma-position/complete", {"given": {"elbow": 1.0}}),
        Http("POST", "/v1/models/puma-position/complete",
             {"x": [None, None, None, 0.5, 0.1, 0.2], "c": [0, 0, 0, 1, -1, 1]}),
        Http("POST", "/v1/models/puma-position/complete", {"x": [None, None, None, True, 0, 0]}),
    ],
    "psom-zenoh": [
        Zenoh(lambda k: k.psom_complete("puma-ik"), {"given": PUMA}),
        Zenoh(lambda k: k.psom_complete("puma-position"),
              {"x": [None, None, None, 0.45, -0.1, 0.3], "n_starts": 3}),
        Zenoh(lambda k: k.psom_complete_batch("puma-position"), {"queries": _ring_targets(4)}),
        Zenoh(lambda k: k.psom_model_get("redundant-arm")),
        Zenoh(lambda k: k.psom_complete("no-such-model"), {"x": [0.1]}),
        Zenoh(lambda k: k.psom_complete("puma-position"), {"x": [None, None, None, 1, 2]}),
    ],
    "psom-models-http": [
        Http("PUT", "/v1/models/golden-square", _square_model(1.0)),
        Http("POST", "/v1/models/golden-square/complete", {"given": {"u": 0.3, "v": 0.8}}),
        Http("PUT", "/v1/models/golden-square", _square_model(2.0)),
        Http("POST", "/v1/models/golden-square/complete", {"given": {"u": 0.3, "v": 0.8}}),
        Http("POST", "/v1/models/golden-square/complete", {"x": [None, 0.25, 0.2]}),
        Http("GET", "/v1/models/golden-square"),
        Http("DELETE", "/v1/models/golden-square"),
        Http("POST", "/v1/models/golden-square/complete", {"given": {"u": 0.3, "v": 0.8}}),
    ],
    # The closed loop, short: one toy, reached by both arms (parks, completions,
    # moves, the scene and arm queries; camera frames and vision objects ride along).
    "reach-demo": [
        Demo(ReachOptions(max_objects=1, constraint=Constraint("joint_variance", 0.0, 0.01))),
    ],
}

SYSTEMS: dict[str, tuple[str, dict[str, str]]] = {
    "psom-http": ("psom,gateway,recorder", {}),
    "psom-zenoh": ("psom,gateway,recorder", {}),
    "psom-models-http": ("psom,gateway,recorder", {}),
    # the default scene (a replay's simulator must hold the same toys); a slow camera and
    # arm state, no hand camera: a small file
    "reach-demo": ("psom,gateway,recorder,arm-sim,vision", {
        "SENSORIMOTOR_ARM_SIM_CAMERA_RATE_HZ": "1", "SENSORIMOTOR_ARM_SIM_STATE_RATE_HZ": "1",
        "SENSORIMOTOR_ARM_SIM_HAND_RATE_HZ": "0"}),
}
"""The services (``up --services``) and environment each set is recorded with; a replay
needs the same services (:func:`recorded_services`)."""


def make_golden(name: str, out_dir: str | Path) -> Path:
    """Record set ``name`` into ``out_dir/NAME.mcap`` (and ``NAME.json``); return the path."""
    steps = SETS[name]
    path = Path(out_dir) / f"{name}.mcap"
    path.parent.mkdir(parents=True, exist_ok=True)
    services, env = SYSTEMS.get(name, (None, {}))
    # made beside the old pair and swapped in only when whole: a failed run leaves it as it was
    with tempfile.TemporaryDirectory(dir=path.parent, prefix=f".{name}-") as scratch:
        new = Path(scratch) / path.name
        with LocalSystem(NAMESPACE, services=services, record=new, extra_env=env) as system:
            _send(steps, system)
        _check_complete(new, steps)
        write_expected(new)
        new.replace(path)
        new.with_suffix(".json").replace(path.with_suffix(".json"))
    return path


def _send(steps: list[Http | Zenoh | Demo], system: LocalSystem) -> None:
    keys = Keys(NAMESPACE)
    with httpx.Client(base_url=system.gateway_url, timeout=60.0) as http, \
            open_session(remote_settings(system.endpoint, NAMESPACE)) as session:
        for step in steps:
            if isinstance(step, Http):
                http.request(step.method, step.path, json=step.body)
            elif isinstance(step, Demo):
                ReachDemo(session, keys, step.options, progress=None).run()
            else:
                try:
                    query(session, step.key(keys), step.body, timeout=60.0)
                except ServiceError:
                    pass  # error replies are part of the set; the recording has them


def _check_complete(path: Path, steps: list[Http | Zenoh | Demo]) -> None:
    recording = open_recording(path, require_complete=True)
    http = sum(m.topic.endswith("/gateway/http") for m in recording.messages)
    zenoh_direct = sum(isinstance(s, Zenoh) for s in steps)
    expected_http = sum(isinstance(s, Http) for s in steps)
    exchanges = sum("/exchange/" in m.topic for m in recording.messages)
    if http != expected_http or exchanges < zenoh_direct:
        raise RecordingError(
            f"{path} holds {http} HTTP and {exchanges} Zenoh exchanges, expected "
            f"{expected_http} and at least {zenoh_direct}: the recorder missed some (run again)")


def expected_records(path: str | Path) -> dict[str, Any]:
    """The JSON document listing every record of a golden file (its ``.json``)."""
    recording = open_recording(path, require_complete=True)
    return {
        "recording": Path(path).name,
        "made_by": "sensorimotor recordings golden",
        "metadata": recording.metadata,
        "messages": [{"topic": m.topic, "schema": m.schema_name, "sequence": m.sequence,
                      "log_time": m.log_time, "publish_time": m.publish_time,
                      "message": m.decoded()} for m in recording.messages],
    }


def write_expected(path: Path) -> Path:
    target = path.with_suffix(".json")
    target.write_text(json.dumps(expected_records(path), indent=1) + "\n")
    return target


def recorded_services(path: str | Path) -> set[str] | None:
    """The services a recording was made with (``up --services``), None if it does not say
    (then every service ``up`` starts by default)."""
    services = recorded_system(open_recording(path).metadata).get("services")
    return {s.strip() for s in services.split(",") if s.strip()} if services else None


def golden_files(directory: str | Path) -> Iterator[Path]:
    """The golden recordings of a folder."""
    yield from sorted(Path(directory).glob("*.mcap"))
