"""Building and reading the sensor and arm messages (schemas ``camera-image``, ``pose``, ...).

Numbers leave numpy here as plain floats; images travel as base64 rows (Foxglove's
RawImage fields) with the camera's intrinsics and optical-frame pose, so a receiver can
back-project pixels without knowing the camera in advance.
"""

from __future__ import annotations

import base64
import binascii
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import pydantic_core
from scipy.spatial.transform import Rotation

from sensorimotor.service.errors import InvalidMessageError
from sensorimotor.service.messages import stamp

CHANNELS = {"rgb8": 3, "mono8": 1}


def vector3(v) -> dict[str, float]:
    x, y, z = (float(c) for c in v)
    return {"x": x, "y": y, "z": z}


def quaternion(q) -> dict[str, float]:
    x, y, z, w = (float(c) for c in q)
    return {"x": x, "y": y, "z": z, "w": w}


def pose(position, orientation) -> dict[str, Any]:
    """A ``pose`` message from a position (3,) and a quaternion (x, y, z, w)."""
    return {"position": vector3(position), "orientation": quaternion(orientation)}


def vec(message: dict[str, float]) -> np.ndarray:
    """A ``vector3`` message as an array (3,)."""
    return np.array([message["x"], message["y"], message["z"]], float)


def quat(message: dict[str, float]) -> np.ndarray:
    """A ``quaternion`` message as an array (x, y, z, w)."""
    return np.array([message["x"], message["y"], message["z"], message["w"]], float)


def now_stamp() -> dict[str, int]:
    return stamp(time.time_ns())


def stamp_ns(message: dict[str, int]) -> int:
    """Nanoseconds since the epoch of a ``time`` message."""
    return int(message["sec"]) * 1_000_000_000 + int(message["nsec"])


def loads_frame(raw: bytes) -> Any:
    """Parse a frame message quickly (pydantic-core; NaN refused).

    :func:`sensorimotor.service.messages.loads` sends any body holding ``e`` and three
    digits (which base64 image data nearly always does) down its careful slow path,
    5 ms for a 160 x 120 frame; this parser takes 0.3 ms. It lets a number beyond float
    range through as infinity, which the schema validation that must follow refuses
    (jsonschema-rs counts no infinity as a number).
    """
    try:
        return pydantic_core.from_json(raw, allow_inf_nan=False)
    except ValueError as exc:
        raise InvalidMessageError(f"the frame is not valid JSON: {exc}") from None


def rotation_of(quaternion_xyzw) -> np.ndarray:
    """Rotation matrix (3, 3) of a quaternion (x, y, z, w); refuses non-finite or zero ones."""
    q = np.asarray(quaternion_xyzw, float)
    if q.shape != (4,) or not np.all(np.isfinite(q)) or not np.any(q):
        raise InvalidMessageError(f"an orientation is 4 finite numbers, not all 0; got "
                                  f"{q.tolist()}", where="orientation")
    q = q / np.abs(q).max()  # only the direction counts: 1e300 or 1e-300 scales alike
    return Rotation.from_quat(q).as_matrix()


def image_message(image: np.ndarray, camera: str, sequence: int, captured_ns: int,
                  info=None, frame_id: str = "") -> dict[str, Any]:
    """A ``camera-image`` message of an (H, W, 3) RGB or (H, W) grey uint8 frame; ``info``
    (a :class:`~sensorimotor.scenes.camera.CameraInfo`) adds intrinsics and pose."""
    img = np.ascontiguousarray(image, dtype=np.uint8)
    encoding = "rgb8" if img.ndim == 3 else "mono8"
    message: dict[str, Any] = {
        "timestamp": stamp(captured_ns), "frame_id": frame_id or f"{camera}_optical",
        "camera": camera, "sequence": int(sequence), "width": int(img.shape[1]),
        "height": int(img.shape[0]), "encoding": encoding,
        "step": int(img.shape[1] * CHANNELS[encoding]),
        "data": base64.b64encode(img.tobytes()).decode("ascii"),
    }
    if info is not None:
        from sensorimotor.scenes.projection import camera_pose, pose_quaternion

        rotation, position = camera_pose(info)
        message["intrinsics"] = {"K": [float(v) for v in info.intrinsics.ravel()],
                                 "fov_deg": float(info.fov_deg)}
        message["pose"] = pose(position, pose_quaternion(rotation))
    return message


def intrinsics(message: dict[str, Any]) -> np.ndarray:
    """K (3, 3) of a (schema-valid) ``camera-image`` message with intrinsics.

    The schema bounds fx, fy and the skew and fixes the third row to [0, 0, 1]; here the
    principal point must lie within the image widened by its size on every side (beyond
    that a K is a mistake, not a camera, and every position from it would be wrong).

    Raises
    ------
    InvalidMessageError
        K holds a number beyond float range, or its principal point is that far off.
    """
    try:
        K = np.asarray(message["intrinsics"]["K"], float).reshape(3, 3)
    except OverflowError:
        raise InvalidMessageError("K holds a number beyond float range",
                                  where="intrinsics.K") from None
    width, height = message["width"], message["height"]
    cx, cy = K[0, 2], K[1, 2]
    if not (-width <= cx <= 2 * width and -height <= cy <= 2 * height):
        raise InvalidMessageError(
            f"the principal point ({cx:g}, {cy:g}) of K is farther than the image's size "
            f"({width} x {height} px) outside the image", where="intrinsics.K")
    return K


@dataclass
class DecodedImage:
    """A received frame: pixels (H, W, 3) or (H, W), and the camera if the message had it."""

    pixels: np.ndarray
    camera: str
    sequence: int
    captured_ns: int
    intrinsics: np.ndarray | None
    rotation: np.ndarray | None
    position: np.ndarray | None


def decode_image(message: dict[str, Any], *, need_camera: bool = False) -> DecodedImage:
    """The pixels and camera of a (schema-valid) ``camera-image`` message.

    Raises
    ------
    InvalidMessageError
        The data is not base64 of ``height * step`` bytes, ``step`` does not fit
        ``width`` and the encoding, K is wrong (see :func:`intrinsics`), or
        (``need_camera``) intrinsics or pose are missing.
    """
    channels = CHANNELS[message["encoding"]]
    # the schema's integers include 160.0 (JSON Schema counts whole floats as integers)
    width, height, step = (int(message[k]) for k in ("width", "height", "step"))
    if step != width * channels:
        raise InvalidMessageError(f"step {step} does not match width {width} x {channels} "
                                  f"channel(s) of {message['encoding']}", where="step")
    try:
        raw = base64.b64decode(message["data"], validate=True)
    except (binascii.Error, ValueError) as exc:
        raise InvalidMessageError(f"data is not base64: {exc}", where="data") from None
    if len(raw) != height * step:
        raise InvalidMessageError(f"data holds {len(raw)} bytes, height x step is "
                                  f"{height * step}", where="data")
    pixels = np.frombuffer(raw, np.uint8).reshape((height, width, channels) if channels > 1
                                                  else (height, width))
    K = intrinsics(message) if "intrinsics" in message else None
    rotation = position = None
    if "pose" in message:
        rotation = rotation_of(quat(message["pose"]["orientation"]))
        position = vec(message["pose"]["position"])
    if need_camera and (K is None or rotation is None):
        raise InvalidMessageError("the image needs its camera's intrinsics and pose to be "
                                  "located in the world", where="intrinsics" if K is None
                                  else "pose")
    return DecodedImage(pixels, message["camera"], int(message["sequence"]),
                        stamp_ns(message["timestamp"]), K, rotation, position)
