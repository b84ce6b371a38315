"""Errors of :mod:`sensorimotor.kinematics`."""

from __future__ import annotations

from sensorimotor.errors import InvalidInputError, SensorimotorError


class KinematicsError(SensorimotorError):
    """Root of the errors raised by the kinematics package."""


class JointArrayShapeError(KinematicsError, InvalidInputError):
    """A joint array does not have the shape ``(B, n_joints)`` (or ``(n_joints,)``).

    ``n_joints`` may be a tuple of accepted joint counts (e.g. ``(3, 6)``).
    """

    def __init__(self, shape: tuple[int, ...], n_joints: int | tuple[int, ...]) -> None:
        self.shape = shape
        self.n_joints = n_joints
        counts = n_joints if isinstance(n_joints, tuple) else (n_joints,)
        want = " or ".join(f"(B, {n}) or ({n},)" for n in counts)
        super().__init__(f"joint angles must have shape {want}, got {shape}")


class JointArrayValueError(KinematicsError, InvalidInputError):
    """A joint array is not a rectangular array of finite real numbers (radians)."""


class SamplingArgumentError(KinematicsError, InvalidInputError):
    """A sampling argument is unusable: a negative count, a bad seed or joint count."""


class UnknownArmError(KinematicsError, InvalidInputError):
    """A URDF was requested for an arm name the package does not know."""

    def __init__(self, name: str, known: list[str]) -> None:
        self.name = name
        super().__init__(f"unknown arm {name!r}; known arms: {', '.join(known)}")
