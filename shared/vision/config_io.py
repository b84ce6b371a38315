"""Reading saved configurations: a JSON file, then its objects checked field by field.

A fault becomes a vision error that says what is wrong: :class:`PipelineFileError`
(naming the file) when the file cannot be read or is not JSON,
:class:`PipelineConfigError` (naming the field) when an object lacks a field, has an
unknown one or holds a value of another kind than the field's default.
"""

from __future__ import annotations

import json
from dataclasses import MISSING, fields
from pathlib import Path

import numpy as np

from sensorimotor.checks import is_integer, is_real
from sensorimotor.vision.errors import PipelineConfigError, PipelineFileError


def read_json(file: Path, what: str):
    """The JSON document in ``file`` (``what`` names it in messages).

    Raises
    ------
    PipelineFileError
        if the file is missing or unreadable, or not UTF-8 JSON.
    """
    try:
        text = Path(file).read_text(encoding="utf-8")
    except OSError as exc:
        raise PipelineFileError(f"cannot read {what} {file}: {exc.strerror or exc}") from exc
    except UnicodeDecodeError as exc:
        raise PipelineFileError(f"{what} {file} is not UTF-8 text: {exc}") from exc
    try:
        return json.loads(text)
    except (ValueError, RecursionError) as exc:
        raise PipelineFileError(f"{what} {file} is not valid JSON: {exc}") from exc


def config_fields(value, kind: type, where: str, required: tuple[str, ...] = (),
                  nested: tuple[str, ...] = ()) -> dict:
    """The fields of the dataclass ``kind`` given by the JSON object ``value``.

    Parameters
    ----------
    value : the object (a dict) read from JSON.
    kind : the frozen dataclass it describes.
    where : the object's dotted path in messages, e.g. ``"features.bank"`` (``""``: the
        top level, "the configuration").
    required : fields that must be present (the others take their defaults).
    nested : fields holding objects of their own, returned unchecked.

    Returns
    -------
    dict of field name -> value; a list is returned as a tuple.

    Raises
    ------
    PipelineConfigError
        if ``value`` is not an object, lacks a required field, has an unknown one, or a
        field's value is not of its default's kind (true/false, integer, number, string,
        list of integers or numbers).
    """
    name = where or "the configuration"
    if not isinstance(value, dict):
        raise PipelineConfigError(f"{name} must be an object, got {_json_kind(value)}")
    known = {f.name: f for f in fields(kind)}
    unknown = sorted(set(value) - set(known), key=str)
    if unknown:
        raise PipelineConfigError(f"{name} has unknown field(s) "
                                  f"{', '.join(repr(k) for k in unknown)}")
    missing = [k for k in required if k not in value]
    if missing:
        raise PipelineConfigError(f"{name} lacks the field(s) "
                                  f"{', '.join(repr(k) for k in missing)}")
    out = {}
    for key, item in value.items():
        out[key] = item if key in nested else _checked(item, _default(known[key]),
                                                       f"{where}.{key}" if where else key)
    return out


def _default(f):
    if f.default is not MISSING:
        return f.default
    return f.default_factory() if f.default_factory is not MISSING else None


def _checked(value, default, where: str):
    """``value`` if it is of ``default``'s kind (a list becomes a tuple)."""
    if isinstance(default, bool):
        if not isinstance(value, bool | np.bool_):
            raise PipelineConfigError(f"{where} must be true or false, got {value!r}")
        return bool(value)
    if isinstance(default, int) and not is_integer(value):
        raise PipelineConfigError(f"{where} must be an integer, got {value!r}")
    if isinstance(default, float) and not is_real(value):
        raise PipelineConfigError(f"{where} must be a number, got {value!r}")
    if isinstance(default, str) and not isinstance(value, str):
        raise PipelineConfigError(f"{where} must be a string, got {value!r}")
    if isinstance(default, tuple):
        integers = bool(default) and is_integer(default[0])
        ok = is_integer if integers else is_real
        if not isinstance(value, list | tuple) or not all(ok(v) for v in value):
            raise PipelineConfigError(f"{where} must be a list of "
                                      f"{'integers' if integers else 'numbers'}, got {value!r}")
        return tuple(value)
    return value


def _json_kind(value) -> str:
    if value is None:
        return "null"
    kinds = {list: "a list", str: "a string", bool: "true or false", int: "a number",
             float: "a number"}
    return kinds.get(type(value), type(value).__name__)
