"""``sensorimotor demo reach``: the closed perception-action loop, measured.

With the system up (arm simulator, vision service, PSOM server), for each arm:

1. both arms go to their park poses, out of the table camera's view;
2. the first camera frame taken after that, as the vision service reports it, lists
   the objects (class, position on the table);
3. for each object: a fresh frame after parking; the object's detection in it; a reach
   target ``clearance`` above its estimated position, moved into the arm's base frame
   and kinematic units; a completion query to the arm's PSOM (``puma-position`` or
   ``puma-ik`` for the PUMA; ``redundant-arm`` with a soft constraint such as
   ``joint_variance = 0`` at weight 0.01); the completed joints sent as a ``move``;
   when the arm has settled, the tool position it reached is compared with the point
   ``clearance`` above the object's true position (the simulator's ground truth,
   queried for evaluation only); then the arm parks again.

Per object: ``class`` (vision), ``true_class`` (ground truth nearest to the estimate),
``target_error_mm`` (vision's 3-D estimate against the true position),
``reach_error_mm`` (tool against the true target), ``latency_ms`` (capture of the
frame the command came from, to the joint command being sent: rendering, vision,
completion), ``move_ms`` (command to settled, bounded joint speed).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from sensorimotor import __version__
from sensorimotor.kinematics import puma
from sensorimotor.service import keys as K
from sensorimotor.service import messages
from sensorimotor.service.client import AliveServices, query
from sensorimotor.service.errors import ServiceError, ServiceTimeoutError
from sensorimotor.service.keys import Keys
from sensorimotor_services.sensor_messages import (
    decode_image,
    loads_frame,
    rotation_of,
    stamp_ns,
    vec,
)

NEEDED = (K.ARM_SIM_SERVICE, K.VISION_SERVICE, K.PSOM_SERVICE)
GOAL_MM = 10.0
GOAL_LATENCY_MS = 50.0


@dataclass(frozen=True)
class Constraint:
    """A soft constraint of the redundant arm: dimension, target value, weight."""

    name: str = "joint_variance"
    value: float = 0.0
    weight: float = 0.01

    @classmethod
    def parse(cls, text: str) -> Constraint:
        """``NAME=VALUE:WEIGHT`` (e.g. ``joint_variance=0:0.01``)."""
        try:
            name, rest = text.split("=", 1)
            value, weight = rest.split(":", 1)
            return cls(name.strip(), float(value), float(weight))
        except ValueError:
            raise ValueError(f"a constraint is NAME=VALUE:WEIGHT, e.g. joint_variance=0:0.01; "
                             f"got {text!r}") from None


@dataclass(frozen=True)
class ReachOptions:
    """What the demo does; see :func:`run_demo`."""

    arms: tuple[str, ...] = ("puma", "redundant")
    puma_model: str = "puma-position"
    constraint: Constraint = field(default_factory=Constraint)
    clearance: float = 0.10
    max_objects: int = 0
    camera: str = "table"
    timeout: float = 180.0
    snapshots: bool = False


class CameraFeed:
    """The vision service's objects of one camera (and, for pictures, its frames)."""

    def __init__(self, session: zenoh.Session, keys: Keys, camera: str, images: bool) -> None:
        self._cond = threading.Condition()
        self.vision: dict[str, Any] | None = None
        self.received_ns = 0
        self._frames: dict[int, bytes] = {}
        self._subs = [session.declare_subscriber(keys.vision_objects(camera), self._on_vision)]
        if images:
            self._subs.append(session.declare_subscriber(keys.camera_image(camera),
                                                         self._on_image))

    def _on_vision(self, sample: zenoh.Sample) -> None:
        message = messages.loads(sample.payload.to_bytes())
        with self._cond:
            self.vision, self.received_ns = message, time.time_ns()
            self._cond.notify_all()

    def _on_image(self, sample: zenoh.Sample) -> None:
        raw = sample.payload.to_bytes()
        with self._cond:
            self._frames[len(self._frames)] = raw
            while len(self._frames) > 8:
                self._frames.pop(next(iter(self._frames)))

    def fresh(self, after_ns: int, timeout: float) -> tuple[dict[str, Any], int]:
        """The first vision message of a frame captured after ``after_ns``, and when it came."""
        def ready() -> bool:
            return self.vision is not None and stamp_ns(self.vision["timestamp"]) > after_ns
        with self._cond:
            if not self._cond.wait_for(ready, timeout):
                raise ServiceTimeoutError(
                    f"no vision objects of a frame newer than the arms' parking within "
                    f"{timeout:g} s: is the camera publishing and the vision service trained?")
            return self.vision, self.received_ns

    def image(self, sequence: int) -> np.ndarray | None:
        """The frame of ``sequence``, if it is still held."""
        with self._cond:
            raws = list(self._frames.values())
        for raw in reversed(raws):
            message = loads_frame(raw)
            if message["sequence"] == sequence:
                return decode_image(message).pixels
        return None

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()


@dataclass
class ArmFrame:
    """An arm's description: base rotation (3, 3), base position (3,), scale, park, model."""

    name: str
    rotation: np.ndarray
    base: np.ndarray
    scale: float
    park: list[float]
    model: str
    n_joints: int
    urdf: str
    info: dict[str, Any]

    @classmethod
    def of(cls, info: dict[str, Any]) -> ArmFrame:
        base = info["base"]
        return cls(info["arm"], rotation_of([base["orientation"][c] for c in "xyzw"]),
                   vec(base["position"]), float(info["scale"]), list(info["park"]),
                   info["model"], int(info["n_joints"]), info["urdf"], info)

    def to_base(self, point: np.ndarray) -> np.ndarray:
        return (np.asarray(point, float) - self.base) @ self.rotation / self.scale


def ik_request(arm: ArmFrame, target: np.ndarray, options: ReachOptions
               ) -> tuple[str, dict[str, Any]]:
    """The PSOM model and completion request that give ``arm``'s joints for ``target``."""
    x, y, z = (float(v) for v in arm.to_base(target))
    if arm.urdf == "puma560":
        if options.puma_model == "puma-ik":
            return "puma-ik", {"given": {"x": x, "y": y, "z": z}}
        return options.puma_model, {"x": [None, None, None, x, y, z]}
    c = options.constraint
    return arm.model, {"given": {"x": x, "y": y, "z": z, c.name: c.value},
                       "weights": {c.name: c.weight}}


def joints_of(arm: ArmFrame, reply: dict[str, Any]) -> list[float]:
    """The joint command from a completion: the PUMA's wrist stays at its home angles when
    the model is position-only."""
    x = reply["x"]
    if arm.urdf == "puma560" and len(x) == 6:
        return [*x[:3], *(float(v) for v in puma.HOME[3:])]
    return [float(v) for v in x[:arm.n_joints]]


class ReachDemo:
    """One run of the demo on an open session (see the module documentation)."""

    def __init__(self, session: zenoh.Session, keys: Keys, options: ReachOptions,
                 progress=print) -> None:
        self.session, self.keys, self.options = session, keys, options
        self.say = progress or (lambda *_a, **_k: None)
        self.results: list[dict[str, Any]] = []
        self.snapshots: list[dict[str, Any]] = []
        self.first_view: dict[str, Any] | None = None

    def _q(self, key: str, body: Any = None, timeout: float = 60.0) -> Any:
        return query(self.session, key, body, timeout=timeout)

    def run(self) -> dict[str, Any]:
        o = self.options
        with AliveServices(self.session, self.keys) as alive:
            if not alive.wait_for(list(NEEDED), 30.0):
                missing = [s for s in NEEDED if not alive.is_alive(s)]
                raise ServiceTimeoutError(f"{', '.join(missing)} not running; start the system "
                                          "with 'sensorimotor up' (or use --start)")
        self.truth = self._q(self.keys.scene_objects())
        arms = {a["arm"]: ArmFrame.of(a) for a in self._q(self.keys.arms())["arms"]}
        unknown = [a for a in o.arms if a not in arms]
        if unknown:
            raise ServiceError(f"no arm {unknown}; the simulator has {', '.join(arms)}")
        self.arms = arms
        self._warm_up()
        feed = CameraFeed(self.session, self.keys, o.camera, o.snapshots)
        started = time.monotonic()
        try:
            settled = self._park_all()
            view, _ = feed.fresh(settled, o.timeout)
            self.first_view = {"vision": view, "image": feed.image(view["sequence"])}
            objects = [vec(d["position"]) for d in view["objects"]]
            if o.max_objects:
                objects = objects[:o.max_objects]
            self.say(f"vision sees {len(view['objects'])} objects: "
                     + ", ".join(d["class"] for d in view["objects"]))
            for name in o.arms:
                for index, seen in enumerate(objects):
                    self.results.append(self._reach(arms[name], index, seen, feed))
                    settled = self._park_all()
        finally:
            feed.close()
        return self.report(time.monotonic() - started)

    def _warm_up(self) -> None:
        """One completion per arm's model before measuring (the first pays for caches)."""
        centre = vec(self.truth["table"]["centre"]) + [0.0, 0.0, self.options.clearance]
        for name in self.options.arms:
            model, request = ik_request(self.arms[name], centre, self.options)
            try:
                self._q(self.keys.psom_complete(model), request, timeout=30.0)
            except ServiceError as exc:
                raise ServiceError(f"the PSOM server cannot complete {model}: {exc}") from None

    def _park_all(self) -> int:
        """Park every arm; the time (ns) when the last one settled."""
        for arm in self.arms.values():
            reply = self._q(self.keys.arm_op(arm.name, K.OP_ARM_MOVE), {"joints": arm.park})
            if reply["outcome"] != "settled":
                raise ServiceError(f"{arm.name} did not settle in its park pose "
                                   f"({reply['outcome']})")
        return time.time_ns()

    def _reach(self, arm: ArmFrame, index: int, seen: np.ndarray, feed: CameraFeed
               ) -> dict[str, Any]:
        o = self.options
        view, received = feed.fresh(time.time_ns(), o.timeout)
        captured = stamp_ns(view["timestamp"])
        if not view["objects"]:
            return self._failure(arm, index, "vision saw no object in the fresh frame")
        det = min(view["objects"], key=lambda d: np.linalg.norm(vec(d["position"]) - seen))
        estimate = vec(det["position"])
        target = estimate + [0.0, 0.0, o.clearance]
        model, request = ik_request(arm, target, o)
        asked = time.time_ns()
        try:
            completion = self._q(self.keys.psom_complete(model), request, timeout=10.0)
        except ServiceError as exc:
            return self._failure(arm, index, f"completion failed: {exc}", det)
        joints = joints_of(arm, completion)
        commanded = time.time_ns()
        try:
            moved = self._q(self.keys.arm_op(arm.name, K.OP_ARM_MOVE), {"joints": joints},
                            timeout=120.0)
        except ServiceError as exc:
            return self._failure(arm, index, f"move refused: {exc}", det)
        tool = vec(moved["tool"]["position"])
        truth = min(self.truth["objects"], key=lambda t: np.linalg.norm(
            vec(t["position"])[:2] - estimate[:2]))
        true_pos = vec(truth["position"])
        result = {
            "arm": arm.name, "model": model, "object": index, "class": det["class"],
            "true_class": truth["class"], "confidence": det["confidence"],
            "target_error_mm": float(np.linalg.norm(estimate - true_pos) * 1e3),
            "reach_error_mm": float(np.linalg.norm(tool - (true_pos + [0, 0, o.clearance]))
                                    * 1e3),
            "latency_ms": (commanded - captured) / 1e6,
            "vision_ms": float(view.get("latency_ms", np.nan)),
            "delivery_ms": (received - captured) / 1e6,
            "psom_ms": (commanded - asked) / 1e6,
            "move_ms": float(moved.get("duration_ms", np.nan)),
            "outcome": moved["outcome"], "residual": completion["residual"],
            "estimate": estimate.tolist(), "truth": true_pos.tolist(), "tool": tool.tolist(),
            "joints": joints, "frame": view["sequence"],
        }
        if o.snapshots:
            after, _ = feed.fresh(time.time_ns(), o.timeout)
            image = feed.image(after["sequence"])
            if image is not None:
                self.snapshots.append({"arm": arm.name, "object": index, "image": image})
        self.say(f"{arm.name:9s} {det['class']:11s} (true {truth['class']:11s}) target "
                 f"{result['target_error_mm']:5.1f} mm  reach {result['reach_error_mm']:5.1f} "
                 f"mm  latency {result['latency_ms']:5.1f} ms  move {result['move_ms']:6.0f} ms")
        return result

    def _failure(self, arm: ArmFrame, index: int, why: str, det=None) -> dict[str, Any]:
        self.say(f"{arm.name}: object {index}: {why}")
        return {"arm": arm.name, "object": index, "class": det["class"] if det else None,
                "true_class": None, "target_error_mm": None, "reach_error_mm": None,
                "latency_ms": None, "error": why}

    def report(self, seconds: float) -> dict[str, Any]:
        ok = [r for r in self.results if r.get("reach_error_mm") is not None]
        latency = np.array([r["latency_ms"] for r in ok]) if ok else np.array([np.nan])
        named = sum(r["class"] == r["true_class"] for r in ok)
        reached = sum(r["reach_error_mm"] <= GOAL_MM for r in ok)
        summary = {
            "reaches": len(self.results), "completed": len(ok),
            "named_correctly": int(named), "reached_within_10mm": int(reached),
            "target_error_mm_max": max((r["target_error_mm"] for r in ok), default=None),
            "reach_error_mm_median": float(np.median([r["reach_error_mm"] for r in ok]))
            if ok else None,
            "reach_error_mm_max": max((r["reach_error_mm"] for r in ok), default=None),
            "latency_ms_p50": float(np.nanpercentile(latency, 50)),
            "latency_ms_p90": float(np.nanpercentile(latency, 90)),
            "latency_ms_max": float(np.nanmax(latency)),
        }
        summary["goals_met"] = bool(
            ok and len(ok) == len(self.results) and named == len(ok) and reached == len(ok)
            and summary["latency_ms_p50"] <= GOAL_LATENCY_MS)
        o = self.options
        return {
            "demo": "reach", "version": __version__, "results": self.results,
            "summary": summary,
            "goals": {"named": "every object", "reach_error_mm": GOAL_MM,
                      "latency_ms_p50": GOAL_LATENCY_MS},
            "settings": {"arms": list(o.arms), "puma_model": o.puma_model,
                         "constraint": o.constraint.__dict__, "clearance_m": o.clearance,
                         "camera": o.camera, "namespace": self.keys.namespace},
            "scene": [{"class": t["class"], "position": vec(t["position"]).tolist()}
                      for t in self.truth["objects"]],
            "machine": {"host": platform.node(), "cpus": _cpus(),
                        "load_average": list(_load())},
            "seconds": seconds,
        }


def format_table(result: dict[str, Any]) -> str:
    lines = [f"{'arm':9s} {'class':11s} {'true class':11s} {'target mm':>9s} {'reach mm':>8s} "
             f"{'latency ms':>10s} {'move ms':>8s}"]
    for r in result["results"]:
        if r.get("reach_error_mm") is None:
            lines.append(f"{r['arm']:9s} {r.get('class') or '-':11s} failed: {r.get('error')}")
            continue
        lines.append(f"{r['arm']:9s} {r['class']:11s} {r['true_class']:11s} "
                     f"{r['target_error_mm']:9.1f} {r['reach_error_mm']:8.1f} "
                     f"{r['latency_ms']:10.1f} {r['move_ms']:8.0f}")
    s = result["summary"]
    lines.append(f"{s['named_correctly']}/{s['completed']} named correctly, "
                 f"{s['reached_within_10mm']}/{s['completed']} reached within {GOAL_MM:g} mm "
                 f"(max {s['reach_error_mm_max'] or float('nan'):.1f} mm); image-to-command "
                 f"latency p50 {s['latency_ms_p50']:.1f} ms, p90 {s['latency_ms_p90']:.1f} ms; "
                 f"goals {'met' if s['goals_met'] else 'NOT met'} (load average "
                 f"{result['machine']['load_average'][0]:.1f} on {result['machine']['cpus']} "
                 "cores)")
    return "\n".join(lines)


def _load() -> tuple[float, float, float]:
    try:
        return os.getloadavg()
    except OSError:
        return (float("nan"),) * 3


def _cpus() -> int:
    return os.cpu_count() or 0


# -- the command ---------------------------------------------------------------------------
def constraint_option(text: str) -> Constraint:
    """argparse ``type`` of ``--constraint`` (its error names the option)."""
    try:
        return Constraint.parse(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_arguments(parser) -> None:
    """Options of ``sensorimotor demo reach``."""
    from sensorimotor_services.common import (
        add_zenoh_arguments,
        non_negative_float,
        non_negative_int,
        output_file,
        positive_float,
    )

    parser.add_argument("--json", metavar="FILE", type=output_file,
                        help="write the results as JSON")
    parser.add_argument("--plot", metavar="FILE", type=output_file,
                        help="draw the scene, the detections and the reached poses (PNG)")
    parser.add_argument("--arms", default="puma,redundant", metavar="LIST",
                        help="arms to reach with, in order (default puma,redundant)")
    parser.add_argument("--puma-model", default="puma-position",
                        choices=("puma-position", "puma-ik"),
                        help="PSOM for the PUMA: 3-D positioning (default) or the 6-axis one "
                        "given the position only")
    parser.add_argument("--constraint", type=constraint_option,
                        default="joint_variance=0:0.01", metavar="C",
                        help="soft constraint of the redundant arm, NAME=VALUE:WEIGHT "
                        "(default joint_variance=0:0.01, the paper's; e.g. "
                        "distal_from_vertical=0:0.01 points the last link down)")
    parser.add_argument("--clearance", type=non_negative_float, default=0.10, metavar="M",
                        help="reach this far above each object (default 0.10 m)")
    parser.add_argument("--max-objects", type=non_negative_int, default=0, metavar="N",
                        help="reach at most N objects per arm (default all)")
    parser.add_argument("--timeout", type=positive_float, default=180.0, metavar="S",
                        help="wait at most this long for a fresh vision frame (default 180 s, "
                        "room for a first start that trains the classifier)")
    parser.add_argument("--start", action="store_true",
                        help="start a system of its own for the demo (psom, arm-sim, vision on "
                        "free ports) instead of joining the running one")
    parser.add_argument("--record", metavar="FILE",
                        help="with --start: record the run to FILE (MCAP)")
    add_zenoh_arguments(parser)


def main(args) -> int:
    """Run the demo against the running system (or one of its own with ``--start``)."""
    from sensorimotor.service.config import open_session, remote_settings
    from sensorimotor_services.common import write_output, zenoh_settings_from
    from sensorimotor_services.recorder.system import LocalSystem

    options = ReachOptions(arms=tuple(a.strip() for a in args.arms.split(",") if a.strip()),
                           puma_model=args.puma_model,
                           constraint=args.constraint,
                           clearance=args.clearance, max_objects=args.max_objects,
                           timeout=args.timeout, snapshots=bool(args.plot))
    if args.start:
        namespace = args.namespace or "sensorimotor"
        services = "psom,arm-sim,vision" + (",recorder" if args.record else "")
        with LocalSystem(namespace, services=services, record=args.record) as system:
            with open_session(remote_settings(system.endpoint, namespace)) as session:
                result, demo = _run(session, Keys(namespace), options)
    else:
        settings = zenoh_settings_from(args)
        with open_session(settings) as session:
            result, demo = _run(session, settings.keys, options)
    print(format_table(result))
    if args.json:
        write_output(args.json, json.dumps(result, indent=1) + "\n")
        print(f"wrote {args.json}")
    if args.plot:
        from sensorimotor_services.demos.reach_plot import plot

        Path(args.plot).parent.mkdir(parents=True, exist_ok=True)
        plot(result, demo, args.plot)
        print(f"wrote {args.plot}")
    return 0 if result["summary"]["completed"] == result["summary"]["reaches"] else 1


def _run(session: zenoh.Session, keys: Keys, options: ReachOptions):
    demo = ReachDemo(session, keys, options)
    return demo.run(), demo
