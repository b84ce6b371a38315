"""Which errors of a command the user can fix, and their one-line messages.

Errors the user can fix end the command with one line on stderr and exit status 2
(:func:`user_error`): the project's own errors, a missing optional package, a wrong
setting (a ``pydantic`` settings class, named with its environment variable), an
operating-system error on a path the user gave. Anything else is a bug and keeps its
traceback. Options check their own values (``type=`` of argparse, see
:mod:`sensorimotor_services.common`), so that those errors name the option.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path, PurePath

from pydantic import ValidationError
from pydantic_settings import BaseSettings

from sensorimotor.errors import SensorimotorError

OPTIONAL_MODULES = {"gmr": "peers"}
"""Modules of the optional extras (module -> extra) that only some commands import."""


def settings_class(name: str) -> type[BaseSettings] | None:
    """The settings class (a ``BaseSettings``) of this name, if one is loaded."""
    pending = list(BaseSettings.__subclasses__())
    while pending:
        cls = pending.pop()
        if cls.__name__ == name:
            return cls
        pending += cls.__subclasses__()
    return None


def settings_problem(exc: ValidationError) -> str | None:
    """What is wrong with the settings, each named with where its value came from (its
    environment variable or its option); None if ``exc`` is not about settings (a message
    model, say: a bug to show in full)."""
    cls = settings_class(exc.title)
    if cls is None:
        return None
    return "; ".join(_setting_problem(cls, error) for error in exc.errors())


def _setting_problem(cls: type[BaseSettings], error: dict) -> str:
    message = error["msg"].removeprefix("Value error, ")  # pydantic's, before our own text
    if not error["loc"]:
        return f"invalid settings ({cls.__name__}): {message}"
    field = ".".join(str(part) for part in error["loc"])
    variable = f"{cls.model_config.get('env_prefix', '')}{error['loc'][0]}".upper()
    given = error["input"]
    shown = str(given) if isinstance(given, PurePath) else given
    return f"invalid setting {field} (from {_source(variable, shown)}): {message}; got {shown!r}"


def _source(variable: str, given) -> str:
    """Where a bad setting's value came from: the environment variable when it holds that
    value, else the option (which wins over the variable; a default is never wrong)."""
    return variable if os.environ.get(variable) == str(given) else "its option"


def user_path(exc: OSError, args: argparse.Namespace) -> str | None:
    """The path of ``exc`` if it is one the user gave (an argument, an option or a
    ``SENSORIMOTOR_*`` variable), inside one or on the way to one; None for any other
    path, or none (a bug to show in full)."""
    given = [v for v in vars(args).values() if isinstance(v, str | Path) and str(v)]
    given += [v for k, v in os.environ.items() if k.startswith("SENSORIMOTOR_") and v]
    given_paths = [Path(os.path.abspath(v)) for v in given]
    for name in (exc.filename, exc.filename2):
        if not isinstance(name, str | bytes | os.PathLike):
            continue
        path = Path(os.path.abspath(os.fsdecode(name)))
        if any(path == g or g in path.parents or path in g.parents for g in given_paths):
            return os.fsdecode(name)
    return None


def missing_extra(exc: ModuleNotFoundError, args: argparse.Namespace) -> str | None:
    """How to install the optional package ``exc`` is about; None for any other module."""
    if exc.name not in OPTIONAL_MODULES:
        return None
    return (f"'{args.command}' needs the optional package {exc.name!r}; install it with: "
            f"pip install 'sensorimotor[{OPTIONAL_MODULES[exc.name]}]' (make run does)")


def user_error(exc: Exception, args: argparse.Namespace) -> str | None:
    """The one-line message of an error the user can fix, or None (a bug: show it in full)."""
    if isinstance(exc, SensorimotorError):
        return str(exc)
    if isinstance(exc, ModuleNotFoundError):
        return missing_extra(exc, args)
    if isinstance(exc, ValidationError):
        return settings_problem(exc)
    if isinstance(exc, OSError):
        path = user_path(exc, args)
        return None if path is None else f"cannot use {path}: {exc.strerror or exc}"
    return None
