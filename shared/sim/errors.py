"""Errors of the arm simulation; each name says what went wrong."""

from __future__ import annotations

from sensorimotor.errors import InvalidInputError, SensorimotorError


class SimError(SensorimotorError):
    """Root of the errors raised by :mod:`sensorimotor.sim`."""


class UnknownSimArmError(SimError, InvalidInputError):
    """No arm of that name is in the simulated world."""

    def __init__(self, name: str, known: list[str]) -> None:
        self.name = name
        super().__init__(f"no arm named {name!r} in the simulation; arms: {', '.join(known)}")


class JointCommandError(SimError, InvalidInputError):
    """A joint command has the wrong length, a non-finite value, or leaves the joint limits.

    ``where`` names the offending entry (``joints[2]``) when there is one.
    """

    def __init__(self, message: str, where: str | None = None) -> None:
        self.where = where
        super().__init__(message)


class SimArgumentError(SimError, InvalidInputError):
    """An argument of the world is not valid: a time step that is not finite and >= 0,
    two arms of one name, a command id that was never issued."""


class SimClosedError(SimError):
    """The world was closed; nothing can be asked of it any more."""
