"""The gateway's pydantic models for arms, cameras, vision and attention.

Like :mod:`~sensorimotor_services.gateway.models` they mirror JSON Schemas in
``schemas/`` (the source of truth; ``tests/services/test_gateway_models.py``
checks that both accept and refuse the same documents) and validate strictly:
booleans and strings are not numbers, NaN and infinities are refused, unknown fields too.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import AfterValidator, ConfigDict, Field, WithJsonSchema
from pydantic_core import PydanticCustomError

from sensorimotor.service.keys import NAME_PATTERN
from sensorimotor_services.gateway.models import Bool, Integer, Number, Text, _Message, integer

Joints = Annotated[list[Number], Field(min_length=1, max_length=16,
                                       description="joint angles (rad), base joint first")]
JointList = Annotated[list[Number], Field(min_length=1, max_length=16)]
"""Joint angles in a reply (each field says which)."""
Positive = Annotated[Number, Field(gt=0)]
NonNegative = Annotated[Number, Field(ge=0)]
Name = Annotated[Text, Field(pattern=NAME_PATTERN)]
"""An arm or camera name."""
Count = integer(ge=0)
AtLeastOne = integer(ge=1)
Nanoseconds = integer(ge=0, le=999_999_999)
Pixels = integer(ge=1, le=4096)
RowBytes = integer(ge=1)
HOME = [0.0, 0.7853981633974483, -3.141592653589793, 0.0, 0.7853981633974483, 0.0]
"""The PUMA's home pose (the docs' example; arm names go in the path, e.g. puma)."""


class FkRequest(_Message):
    """Joint angles whose tool pose is wanted (the arm does not move)."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [{"joints": HOME}]})
    joints: Joints


class MoveRequest(_Message):
    """Move there at bounded speed; the answer comes once the arm has settled."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={
        "examples": [{"joints": HOME, "speed": 1.0}]})
    joints: Joints
    speed: Positive = Field(None, description="joint speed (rad/s), at most the arm's "  # type: ignore[assignment]
                            "max_speed")
    timeout_s: Annotated[Number, Field(gt=0, le=600)] = Field(  # type: ignore[assignment]
        None, description="give up waiting after this long (default 30 s)")


class Vector3(_Message):
    x: Number
    y: Number
    z: Number


class Quaternion(_Message):
    x: Number
    y: Number
    z: Number
    w: Number


class Pose(_Message):
    position: Vector3
    orientation: Quaternion


class Time(_Message):
    sec: Count
    nsec: Nanoseconds


def _const(value: int) -> Any:
    """A number equal to ``value`` (JSON Schema's ``const``: 0 and 0.0 alike, never false)."""

    def check(number: float) -> float:
        if number != value:
            raise PydanticCustomError("const", "must be {value}", {"value": value})
        return number

    return Annotated[Number, AfterValidator(check), WithJsonSchema({"const": value})]


FocalLength = Annotated[Number, Field(gt=0, le=1e6, description="px")]
K_MATRIX = tuple[
    Annotated[FocalLength, Field(description="fx")],
    Annotated[Number, Field(ge=-1e6, le=1e6, description="skew")],
    Annotated[Number, Field(description="cx (px; the service checks it is near the image)")],
    _const(0),
    Annotated[FocalLength, Field(description="fy")],
    Annotated[Number, Field(description="cy (px; the service checks it is near the image)")],
    _const(0),
    _const(0),
    _const(1),
]


class Intrinsics(_Message):
    K: K_MATRIX = Field(description="3x3 pinhole camera matrix [[fx, s, cx], [0, fy, cy], "
                        "[0, 0, 1]] in pixels, row-major, for x right, y down, z forward")
    fov_deg: Number = Field(None, description="vertical field of view")  # type: ignore[assignment]


class CameraImage(_Message):
    """One camera frame (Foxglove RawImage fields, data base64) with intrinsics and pose."""

    timestamp: Time
    frame_id: Text = None  # type: ignore[assignment]
    camera: Name
    sequence: Count
    width: Pixels
    height: Pixels
    encoding: Literal["rgb8", "mono8"]
    step: RowBytes
    data: Text = Field(description="row-major pixels, base64")
    intrinsics: Intrinsics = None  # type: ignore[assignment]
    pose: Pose = Field(None, description="the optical frame in the world")  # type: ignore[assignment]


class ArmInfo(_Message):
    """One simulated arm: joints, limits, where its base stands, its scale and rest pose, and
    the PSOM model that inverts it."""

    arm: Name
    urdf: Text
    n_joints: AtLeastOne
    joint_names: list[Text]
    limits: list[Annotated[list[Number], Field(min_length=2, max_length=2)]] = Field(
        description="[low, high] per joint (rad)")
    base: Pose
    scale: Positive = Field(description="the kinematic model's lengths are multiplied by this")
    park: JointList = Field(description="rest pose out of the table camera's view (rad)")
    max_speed: Positive = Field(description="rad/s")
    model: Text = Field(description="PSOM model of this arm's kinematics (base frame, "
                        "kinematic units)")


class ArmList(_Message):
    """The arms the simulator runs."""

    arms: list[ArmInfo]


class ArmState(_Message):
    """One arm now: joint angles, its target, the tool pose in the world."""

    arm: Name
    timestamp: Time
    sequence: Count = None  # type: ignore[assignment]
    sim_time: NonNegative = Field(None, description="simulated seconds since start")  # type: ignore[assignment]
    joints: JointList = Field(description="joint angles (rad)")
    target: JointList = Field(description="target joint angles (rad)")
    moving: Bool
    command: Count = Field(description="how many commands the arm has accepted; the target "
                           "is that of the last")
    tool: Pose


class FkReply(_Message):
    """Where the joints would put the tool, in the world frame."""

    arm: Name
    joints: JointList
    tool: Pose


class MoveReply(_Message):
    """How a move ended and the pose reached."""

    arm: Name
    outcome: Literal["settled", "preempted", "timeout"]
    command: AtLeastOne = Field(description="the number of this move's command (the arm "
                                "state counts them)")
    joints: JointList = Field(description="joint angles reached (rad)")
    target: JointList = Field(description="this move's target (rad); when it was preempted "
                              "the arm heads for the newer command's (see the arm state)")
    tool: Pose
    duration_ms: NonNegative = Field(  # type: ignore[assignment]
        None, description="wall time from the command to the reply")
    timestamp: Time = None  # type: ignore[assignment]


class FrameCounters(_Message):
    """Frame counters of a service since it started."""

    received: Count
    processed: Count
    dropped: Count = Field(description="frames replaced by a newer one before they were "
                           "processed (newest wins)")
    failed: Count = None  # type: ignore[assignment]


class ImagePoint(_Message):
    u: Number = Field(description="column (px)")
    v: Number = Field(description="row (px)")


class VisionObject(_Message):
    """One recognised object: class, confidence, ROI, fixation point, place on the table."""

    class_: Text = Field(alias="class")
    confidence: Annotated[Number, Field(ge=0, le=1)]
    roi: list[Integer] = Field(min_length=4, max_length=4,
                               description="x0, y0, x1, y1 (inclusive pixels)")
    fixation: ImagePoint = Field(description="intensity centroid, where the jets are taken")
    centroid: ImagePoint = Field(  # type: ignore[assignment]
        None, description="mask centroid, back-projected for the position")
    area: Count = None  # type: ignore[assignment]
    position: Vector3 = Field(description="on the table plane (m), back-projected with the "
                              "camera's intrinsics and pose")
    height: Number = Field(None, description="class height used against parallax (m)")  # type: ignore[assignment]


class VisionObjects(_Message):
    """What vision found in one frame (see schema vision-objects)."""

    timestamp: Time = Field(description="the image's capture time")
    camera: Name
    sequence: Count = Field(description="the image's sequence number")
    objects: list[VisionObject]
    frames: FrameCounters = None  # type: ignore[assignment]
    latency_ms: NonNegative = Field(None, description="image capture to publication")  # type: ignore[assignment]


class Fingertip(_Message):
    finger: Literal["thumb", "index", "middle", "ring", "little"]
    u: Number
    v: Number
    visible: Bool = None  # type: ignore[assignment]


class Fingertips(_Message):
    """Fingertip positions found by the zoom cascade in one hand image."""

    timestamp: Time
    camera: Name
    sequence: Count
    fingertips: list[Fingertip]
    frames: FrameCounters = None  # type: ignore[assignment]
    latency_ms: NonNegative = None  # type: ignore[assignment]


class HandPosture(_Message):
    """The hand posture from four fingertips by the PSOM server's hand-posture model; when
    the model is not served, posture is null and reason says why."""

    timestamp: Time
    camera: Name
    sequence: Count
    model: Text
    posture: dict[str, Number] | None = Field(
        description="open, fist, grip, roll, pitch (angles in rad)")
    residual: NonNegative | None = None
    reason: Text = None  # type: ignore[assignment]
    frames: FrameCounters = None  # type: ignore[assignment]
    latency_ms: NonNegative = None  # type: ignore[assignment]


class LocateReply(_Message):
    """Fingertips and posture of one hand image (see schema attention-locate-reply)."""

    fingertips: Fingertips
    posture: HandPosture


SCHEMA_OF: dict[str, Any] = {
    "arm-fk-request": FkRequest,
    "arm-move-request": MoveRequest,
    "camera-image": CameraImage,
    "arm-info": ArmInfo,
    "arm-list": ArmList,
    "arm-state": ArmState,
    "arm-fk-reply": FkReply,
    "arm-move-reply": MoveReply,
    "vision-objects": VisionObjects,
    "attention-locate-reply": LocateReply,
    "fingertips": Fingertips,
    "hand-posture": HandPosture,
    "pose": Pose,
    "time": Time,
}
"""The request and reply models and the schema each mirrors (the agreement test,
``tests/services/test_gateway_models.py``, walks this)."""
