"""The exception root of the sensorimotor library.

Every error the library raises on purpose derives from :class:`SensorimotorError`,
so a caller (a service, the CLI) can catch the library's errors in one place and
let programming errors through. Each sub-package defines its own subclasses in
its own ``errors`` module.
"""


class SensorimotorError(Exception):
    """Root of all errors raised by the sensorimotor library."""


class InvalidInputError(SensorimotorError, ValueError):
    """An argument has the wrong shape, type or value; the message says which and why."""


class NotFittedError(SensorimotorError, RuntimeError):
    """A model was used before it was fitted (or loaded); every package's own "not fitted"
    error derives from this one, so one ``except`` catches them all."""
