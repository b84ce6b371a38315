"""Errors of :mod:`sensorimotor.kinematics`."""

from __future__ import annotations

from sensorimotor.errors import InvalidInputError, SensorimotorError


class KinematicsError(SensorimotorError):
    """Root of the errors raised by the kinematics package."""


class JointArrayShapeError(KinematicsError, InvalidInputError):
    """A joint array does not have the shape ``(B, n_joints)`` (or ``(n_joints,)``)."""

    def __init__(self, shape: tuple[int, ...], n_joints: int) -> None:
        self.shape = shape
        self.n_joints = n_joints
        super().__init__(
            f"joint angles must have shape (B, {n_joints}) or ({n_joints},), got {shape}"
        )


class UnknownArmError(KinematicsError, InvalidInputError):
    """A URDF was requested for an arm name the package does not know."""

    def __init__(self, name: str, known: list[str]) -> None:
        self.name = name
        super().__init__(f"unknown arm {name!r}; known arms: {', '.join(known)}")
