"""The gateway's pydantic models for arms, cameras, vision and attention.

Like :mod:`~sensorimotor_services.gateway.models` they mirror JSON Schemas in
``schemas/`` (the source of truth; ``tests/services/test_arm_sim.py``
checks that both accept and refuse the same documents) and validate strictly:
booleans and strings are not numbers, NaN and infinities are refused, unknown fields too.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import ConfigDict, Field

from sensorimotor_services.gateway.models import Bool, Integer, Number, Text, _Message, integer

Joints = Annotated[list[Number], Field(min_length=1, max_length=16,
                                       description="joint angles (rad), base joint first")]
Positive = Annotated[Number, Field(gt=0)]
Count = integer(ge=0)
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


class Intrinsics(_Message):
    K: list[Number] = Field(min_length=9, max_length=9,
                            description="3x3 camera matrix, row-major (x right, y down, z fwd)")
    fov_deg: Number = None  # type: ignore[assignment]


class CameraImage(_Message):
    """One camera frame (Foxglove RawImage fields, data base64) with intrinsics and pose."""

    timestamp: Time
    frame_id: Text = None  # type: ignore[assignment]
    camera: Annotated[Text, Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.\-]{0,63}$")]
    sequence: Count
    width: Pixels
    height: Pixels
    encoding: Literal["rgb8", "mono8"]
    step: RowBytes
    data: Text = Field(description="row-major pixels, base64")
    intrinsics: Intrinsics = None  # type: ignore[assignment]
    pose: Pose = Field(None, description="the optical frame in the world")  # type: ignore[assignment]


class ArmInfo(_Message):
    arm: Text
    urdf: Text
    n_joints: Integer
    joint_names: list[Text]
    limits: list[list[Number]]
    base: Pose
    scale: Number
    park: list[Number]
    max_speed: Number
    model: Text


class ArmList(_Message):
    arms: list[ArmInfo]


class ArmState(_Message):
    arm: Text
    timestamp: Time
    sequence: Integer = None  # type: ignore[assignment]
    sim_time: Number = None  # type: ignore[assignment]
    joints: list[Number]
    target: list[Number]
    moving: Bool
    command: Integer
    tool: Pose


class FkReply(_Message):
    arm: Text
    joints: list[Number]
    tool: Pose


class MoveReply(_Message):
    arm: Text
    outcome: Literal["settled", "preempted", "timeout"]
    command: Integer
    joints: list[Number]
    target: list[Number]
    tool: Pose
    duration_ms: Number = None  # type: ignore[assignment]
    timestamp: Time = None  # type: ignore[assignment]


class VisionObjects(_Message):
    """What vision found in one frame (see schema vision-objects)."""

    timestamp: Time
    camera: Text
    sequence: Integer
    objects: list[dict[str, Any]]
    frames: dict[str, Integer] = None  # type: ignore[assignment]
    latency_ms: Number = None  # type: ignore[assignment]


class LocateReply(_Message):
    """Fingertips and posture of one hand image (see schema attention-locate-reply)."""

    fingertips: dict[str, Any]
    posture: dict[str, Any]


SCHEMA_OF: dict[str, Any] = {
    "arm-fk-request": FkRequest,
    "arm-move-request": MoveRequest,
    "camera-image": CameraImage,
}
"""The request models and the schema each mirrors (the agreement test walks this)."""
