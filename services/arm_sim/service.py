"""The arm simulator: the workcell of :mod:`sensorimotor.sim` stepped in real time, over Zenoh.

Keys (``<ns>`` the namespace, ``<arm>`` one of ``puma``, ``redundant``):

=================================  ===========================================  ==========
key                                what (schemas)                               kind
=================================  ===========================================  ==========
``<ns>/arm/<arm>/joints/cmd``      target joints (arm-joint-command)            subscribed
``<ns>/arm/<arm>/joints/rejected`` a refused command and why (arm-joint-rej.)   published
``<ns>/arm/<arm>/state``           joints, target, tool pose (arm-state)        published
``<ns>/camera/<camera>/image``     table camera, RGB + intrinsics + pose        published
``<ns>/camera/<hand>/image``       hand camera, mono (camera-image)             published
``<ns>/scene/hand``                the hand's true posture (hand-truth)         published
``<ns>/arms``                      none -> arm-list                             queryable
``<ns>/arm/<arm>/info``            none -> arm-info                             queryable
``<ns>/arm/<arm>/current``         none -> arm-state                            queryable
``<ns>/arm/<arm>/fk``              arm-fk-request -> arm-fk-reply               queryable
``<ns>/arm/<arm>/move``            arm-move-request -> arm-move-reply (settled) queryable
``<ns>/scene/objects``             none -> scene-objects (ground truth)         queryable
=================================  ===========================================  ==========

A joint command is parsed strictly, like the fk and move requests; one outside the limits,
with NaN/inf or a number beyond float range, or of the wrong length is refused
(``invalid_joints``, 422, naming the joint or ``speed``) and the arm keeps doing what it
did. A well-formed command to an arm that does not exist is refused with ``unknown_arm``
(404), whatever the key's arm chunk; one put on a wildcard key is refused in the log only (a
refusal there would reach every arm's subscribers). Each refusal echoes the command's
``id``. A newer command supersedes an older one, so when commands come faster than they are
applied the newest win (see
:class:`~sensorimotor_services.arm_sim.commands.CommandQueue`): after a burst the arm heads
for the last command's target.

The read-only queryables (``arms``, ``info``, ``current``, ``scene/objects``) ignore the
payload. The state stream counts its samples in ``sequence`` from 0 without gaps (a gap is a
lost sample); the ``current`` reply carries the ``sequence`` of the latest state published on
the stream (none before the first), so queries never consume stream numbers. Streams are
rendered and published only while someone subscribes to them.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import zenoh

from sensorimotor.errors import SensorimotorError
from sensorimotor.scenes.layout import Region, random_layout
from sensorimotor.scenes.shapes import CLASS_NAMES
from sensorimotor.service import keys as K
from sensorimotor.service import messages
from sensorimotor.service.base import FAST, Request, Service, ServiceOptions, worth_logging
from sensorimotor.service.config import ZenohSettings
from sensorimotor.service.errors import (
    InternalServiceError,
    InvalidMessageError,
    NotFoundError,
    OverloadedError,
    ServiceError,
    ServiceUnavailableError,
)
from sensorimotor.sim import JointCommandError, SimClosedError, SimWorld, UnknownSimArmError
from sensorimotor.sim.arms import default_arms
from sensorimotor_services.arm_sim import commands
from sensorimotor_services.arm_sim.commands import InvalidJointsError
from sensorimotor_services.arm_sim.hand_camera import HandCamera
from sensorimotor_services.arm_sim.settings import ArmSimSettings
from sensorimotor_services.sensor_messages import image_message, now_stamp, pose, vector3

MOTION = "motion"
REACH_REGION = Region((0.5, 0.0), (0.15, 0.15))
"""Where the toys lie: within 15 cm of the table centre (both arms reach all of it)."""
JSON = zenoh.Encoding.APPLICATION_JSON
COMMANDS_WAITING = 64
"""Most joint commands waiting to be applied (see :class:`commands.CommandQueue`)."""
ARM_CHARS = 256
"""Longest arm chunk echoed in a refusal (schema arm-joint-rejection)."""
STOP_POLL_S = 0.1
"""How often a move waiting for its arm looks whether the simulator is stopping."""


class UnknownArmError(NotFoundError):
    code = "unknown_arm"


def scene_layout(settings: ArmSimSettings):
    """The toys of the table: the named classes, or ``n_objects`` distinct ones, seeded."""
    rng = np.random.default_rng(settings.scene_seed)
    if settings.objects.strip():
        names = [n.strip() for n in settings.objects.split(",") if n.strip()]
    else:
        names = [str(n) for n in rng.choice(CLASS_NAMES, settings.n_objects, replace=False)]
    return random_layout(rng, names, REACH_REGION)


class ArmSimulator(Service):
    """Service ``arm-sim`` (see the module documentation)."""

    name = K.ARM_SIM_SERVICE

    def __init__(self, zenoh_settings: ZenohSettings, settings: ArmSimSettings | None = None):
        super().__init__(zenoh_settings, ServiceOptions(lanes={FAST: 4, MOTION: 4}))
        self.settings = settings or ArmSimSettings()
        self.world: SimWorld | None = None
        self.hand: HandCamera | None = None
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._streams: dict[str, zenoh.Publisher] = {}
        self._commands = commands.CommandQueue(COMMANDS_WAITING)
        self._sequence: dict[str, int] = {}
        self._sequence_lock = threading.Lock()

    def describe(self) -> str:
        w, s = self.world, self.settings
        toys = ", ".join(o.class_name for o in w.objects()) if w else "-"
        return (f"arms {', '.join(w.arm_names) if w else '-'}, toys {toys}, camera "
                f"{s.camera} {s.camera_rate_hz:g}/s, hand {s.hand_camera} {s.hand_rate_hz:g}/s")

    # -- life cycle -------------------------------------------------------------------------
    def setup(self) -> None:
        s = self.settings
        arms = [dataclasses.replace(a, max_speed=s.max_speed) for a in default_arms()]
        self.world = SimWorld(arms, scene_layout(s))
        self.camera = self.world.table.overhead_camera(
            s.camera_width, s.camera_height, s.camera_fov_deg, s.camera_distance)
        if s.hand_rate_hz > 0:
            self.hand = HandCamera(s.hand_seed)
        k = self.keys
        # the read-only queryables take no request: they ignore the payload (parse=False)
        self.queryable(k.arms(), self.list_arms, operation=K.OP_ARMS, reply_schema="arm-list",
                       parse=False)
        self.queryable(k.arm_any(K.OP_ARM_INFO), self.info, operation=K.OP_ARM_INFO,
                       reply_schema="arm-info", parse=False)
        self.queryable(k.arm_any(K.OP_ARM_CURRENT), self.current, operation=K.OP_ARM_CURRENT,
                       reply_schema="arm-state", parse=False)
        self.queryable(k.arm_any(K.OP_ARM_FK), self.fk, operation=K.OP_ARM_FK,
                       request_schema="arm-fk-request", reply_schema="arm-fk-reply")
        self.queryable(k.arm_any(K.OP_ARM_MOVE), self.move, operation=K.OP_ARM_MOVE,
                       request_schema="arm-move-request", reply_schema="arm-move-reply",
                       lane=MOTION)
        self.queryable(k.scene_objects(), self.objects, operation=K.OP_SCENE_OBJECTS,
                       reply_schema="scene-objects", parse=False)
        self._subscriber = self.session.declare_subscriber(
            k.arm_joint_command("*"), self._on_command)
        self._spawn("arm-sim-ticks", self._tick_loop)
        self._spawn("arm-sim-commands", self._command_loop)
        if s.state_rate_hz > 0:
            self._spawn("arm-sim-state", self._every(s.state_rate_hz, self._publish_states))
        if s.camera_rate_hz > 0:
            self._spawn("arm-sim-camera", self._every(s.camera_rate_hz, self._publish_image))
        if self.hand is not None:
            self._spawn("arm-sim-hand", self._every(s.hand_rate_hz, self._publish_hand))

    def interrupt(self) -> None:
        self._stop.set()
        for thread in self._threads:
            thread.join(5.0)

    def teardown(self) -> None:
        if getattr(self, "_subscriber", None) is not None:
            self._subscriber.undeclare()
        for publisher in self._streams.values():
            publisher.undeclare()
        self._streams.clear()
        if self.hand is not None:
            self.hand.close()
        if self.world is not None:
            self.world.close()

    def _spawn(self, name: str, target: Callable[[], None]) -> None:
        thread = threading.Thread(target=target, name=name, daemon=True)
        self._threads.append(thread)
        thread.start()

    # -- queryables -------------------------------------------------------------------------
    def _arm(self, request: Request) -> str:
        name = self.keys.arm_of_key(request.key)
        if name not in self.world.arm_names:
            raise UnknownArmError(f"no arm named {name[:ARM_CHARS]!r}; arms: "
                                  f"{', '.join(self.world.arm_names)}", where="arm")
        return name

    def list_arms(self, request: Request) -> dict[str, Any]:
        return {"arms": [self._info(n) for n in self.world.arm_names]}

    def info(self, request: Request) -> dict[str, Any]:
        return self._info(self._arm(request))

    def current(self, request: Request) -> dict[str, Any]:
        """The arm now; ``sequence`` is that of the latest state published on the stream
        (absent before the first): a query takes no number from the stream."""
        name = self._arm(request)
        return self._state(name, self._last_sequence(self.keys.arm_state(name)))

    def fk(self, request: Request) -> dict[str, Any]:
        arm = self._arm(request)
        with _joint_errors():
            position, orientation = self.world.fk(arm, request.body["joints"])
        return {"arm": arm, "joints": [float(v) for v in request.body["joints"]],
                "tool": pose(position, orientation)}

    def move(self, request: Request) -> dict[str, Any]:
        arm = self._arm(request)
        body = request.body
        started = time.monotonic()
        with _joint_errors():
            command = self.world.command(arm, body["joints"], body.get("speed"))
        outcome = self._wait_settled(arm, command,
                                     body.get("timeout_s", self.settings.move_timeout_s))
        state = self.world.state(arm)  # its target is a newer command's if preempted
        return {"arm": arm, "outcome": outcome, "command": command,
                "joints": state.joints.tolist(), "target": [float(q) for q in body["joints"]],
                "tool": pose(state.tool_position, state.tool_orientation),
                "duration_ms": (time.monotonic() - started) * 1e3, "timestamp": now_stamp()}

    def _wait_settled(self, arm: str, command: int, timeout: float) -> str:
        """The world's ``wait_settled``, given up when the simulator stops: no tick moves the
        arm then, so the move would only wait out its timeout (30 s by default) and hold up
        the stop (seen: SIGTERM mid-move took 30 s; under ``up`` the arm-sim was killed)."""
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            try:
                outcome = self.world.wait_settled(arm, command,
                                                  max(min(left, STOP_POLL_S), 0.0))
            except SimClosedError:  # the simulator closed its world meanwhile
                outcome = None
            if outcome is not None and (outcome != "timeout" or left <= STOP_POLL_S):
                return outcome
            if outcome is None or self._stop.is_set():
                raise ServiceUnavailableError(
                    f"the arm simulator stopped before arm {arm} reached its target; move it "
                    "again once the simulator is back", where="arm")

    def objects(self, request: Request) -> dict[str, Any]:
        world = self.world
        return {"timestamp": now_stamp(),
                "table": {"height": world.table_height,
                          "centre": vector3(world.table.table_center)},
                "objects": [{"id": o.id, "class": o.class_name, "position": vector3(o.centre),
                             "origin": vector3(o.position), "yaw": o.yaw, "scale": o.scale}
                            for o in world.objects()]}

    def _info(self, name: str) -> dict[str, Any]:
        spec = self.world.spec(name)
        return {"arm": name, "urdf": spec.urdf, "n_joints": spec.n_joints,
                "joint_names": list(spec.joint_names),
                "limits": self.world.limits(name).tolist(),
                "base": pose(spec.base_position, spec.base_quaternion), "scale": spec.scale,
                "park": [float(v) for v in spec.park], "max_speed": spec.max_speed,
                "model": spec.model}

    def _state(self, name: str, sequence: int | None) -> dict[str, Any]:
        state = self.world.state(name)
        message = {"arm": name, "timestamp": now_stamp(), "sim_time": state.time,
                   "joints": state.joints.tolist(), "target": state.target.tolist(),
                   "moving": state.moving, "command": state.command,
                   "tool": pose(state.tool_position, state.tool_orientation)}
        if sequence is not None:
            message["sequence"] = sequence
        return message

    def _next_sequence(self, stream: str) -> int:
        """The number of the next sample on ``stream``: 0, 1, 2... with no gaps."""
        with self._sequence_lock:
            sequence = self._sequence.get(stream, 0)
            self._sequence[stream] = sequence + 1
            return sequence

    def _last_sequence(self, stream: str) -> int | None:
        """The number of the latest sample on ``stream`` (None before the first)."""
        with self._sequence_lock:
            return self._sequence[stream] - 1 if stream in self._sequence else None

    # -- joint commands (subscribed) ---------------------------------------------------------
    def _on_command(self, sample: zenoh.Sample) -> None:
        """On Zenoh's thread: queue the command, never block.

        When the queue is full the newest command wins: it drops the oldest one waiting for
        the same arm, which it supersedes anyway. With none waiting for that arm (the queue
        holds other arms' commands) it is refused as ``overloaded`` (503).
        """
        key, raw = str(sample.key_expr), sample.payload.to_bytes()
        dropped = self._commands.dropped
        if not self._commands.put(key, raw):
            self._reject(self.keys.arm_of_key(key), raw, commands.lenient(raw), OverloadedError(
                f"the simulator has {COMMANDS_WAITING} joint commands of other arms waiting; "
                "retry"), block=False)
        elif self._commands.dropped != dropped and worth_logging(self._commands.dropped):
            self.log.warning("joint commands come faster than they are applied: %d older "
                             "ones dropped so far (superseded by newer ones)",
                             self._commands.dropped)

    def _command_loop(self) -> None:
        while not self._stop.is_set():
            item = self._commands.get(timeout=0.1)
            if item is None:
                continue
            key, raw = item
            arm = self.keys.arm_of_key(key)
            try:
                self._apply_command(arm, raw)
            except Exception as exc:  # a bug: refuse the command, keep the thread alive
                self.log.exception("a joint command for %s failed", arm[:ARM_CHARS])
                self._reject(arm, raw, None, InternalServiceError(
                    f"{type(exc).__name__} while applying the command"))

    def _apply_command(self, arm: str, raw: bytes) -> None:
        try:
            body = messages.loads(raw)
        except InvalidMessageError as exc:  # parsed again leniently to say where, echo the id
            body = commands.lenient(raw)
            self._reject(arm, raw, body, commands.located(exc, body))
            return
        try:
            messages.validate("arm-joint-command", body)
            if arm not in self.world.arm_names:
                raise UnknownArmError(f"no arm named {arm[:ARM_CHARS]!r}", where="arm")
            with _joint_errors():
                self.world.command(arm, body["joints"], body.get("speed"))
        except ServiceError as exc:
            self._reject(arm, raw, body, exc)

    def _reject(self, arm: str, raw: bytes, body: Any, error: ServiceError, *,
                block: bool = True) -> None:
        """Publish a refusal on the command's own ``joints/rejected`` key, whatever its arm
        chunk (put, not a declared publisher: arbitrary chunks must not pile up publishers).

        ``block``: wait for room in a full send queue rather than drop the refusal (a put's
        default; seen in CI under load) - not on Zenoh's own thread, which must never block.
        """
        self.log.warning("refused a joint command for %s: %s", arm[:ARM_CHARS], error)
        if "*" in arm:  # a put on a wildcard key: a refusal there would reach every arm's
            return      # subscribers
        message = {"arm": arm[:ARM_CHARS], "timestamp": now_stamp(),
                   "command": commands.echo(body, raw), "id": commands.command_id(body),
                   "error": error.to_body()}
        try:
            messages.validate("arm-joint-rejection", message)
            self.session.put(self.keys.arm_joint_rejected(arm), messages.dumps(message),
                             encoding=JSON, congestion_control=zenoh.CongestionControl.BLOCK
                             if block else zenoh.CongestionControl.DROP)
        except (zenoh.ZError, ServiceError) as exc:
            self.log.warning("could not publish the refusal: %s", exc)

    # -- periodic work ----------------------------------------------------------------------
    def _tick_loop(self) -> None:
        period = 1.0 / self.settings.tick_hz
        last = time.monotonic()
        while not self._stop.wait(period):
            now = time.monotonic()
            self.world.step(min(now - last, 0.1))
            last = now

    def _every(self, rate_hz: float, work: Callable[[], None]) -> Callable[[], None]:
        period = 1.0 / rate_hz

        def loop() -> None:
            due = time.monotonic()
            while not self._stop.wait(max(due - time.monotonic(), 0.0)):
                due = max(due + period, time.monotonic())
                try:
                    work()
                except (SensorimotorError, zenoh.ZError) as exc:
                    self.log.warning("%s failed: %s", threading.current_thread().name, exc)
        return loop

    def _stream(self, key: str) -> zenoh.Publisher | None:
        """The publisher of ``key`` if someone subscribes to it now, else None."""
        publisher = self._streams.get(key)
        if publisher is None:
            publisher = self.session.declare_publisher(
                key, encoding=JSON, congestion_control=zenoh.CongestionControl.DROP)
            self._streams[key] = publisher
        return publisher if publisher.matching_status.matching else None

    def _put(self, publisher: zenoh.Publisher, document: Any, schema: str) -> None:
        if self.options.validate_replies:
            messages.validate(schema, document)
        publisher.put(messages.dumps(document), encoding=JSON)

    def _publish_states(self) -> None:
        for arm in self.world.arm_names:
            publisher = self._stream(self.keys.arm_state(arm))
            if publisher is not None:
                sequence = self._next_sequence(self.keys.arm_state(arm))
                self._put(publisher, self._state(arm, sequence), "arm-state")

    def _publish_image(self) -> None:
        name = self.settings.camera
        publisher = self._stream(self.keys.camera_image(name))
        if publisher is None:
            return
        captured = time.time_ns()
        rgb = self.world.render_rgb(self.camera)
        sequence = self._next_sequence(name)
        self._put(publisher, image_message(rgb, name, sequence, captured, self.camera),
                  "camera-image")

    def _publish_hand(self) -> None:
        name = self.settings.hand_camera
        publisher = self._stream(self.keys.camera_image(name))
        if publisher is None:
            return
        captured = time.time_ns()
        frame = self.hand.next()
        sequence = self._next_sequence(name)
        self._put(publisher, image_message(frame.image, name, sequence, captured), "camera-image")
        truth = self._stream(self.keys.scene_hand())
        if truth is not None:
            self._put(truth, {"timestamp": messages.stamp(captured), "camera": name,
                              "sequence": sequence, **frame.truth()}, "hand-truth")


class _joint_errors:
    """Turn the library's joint and arm errors into the service's typed errors."""

    def __enter__(self) -> None:
        return None

    def __exit__(self, kind, exc, tb) -> bool:
        if isinstance(exc, JointCommandError):
            raise InvalidJointsError(str(exc), where=exc.where) from None
        if isinstance(exc, UnknownSimArmError):
            raise UnknownArmError(str(exc), where="arm") from None
        return False
