"""JSON messages and their schemas.

Every message type is described by one JSON Schema in the repository's
``schemas/`` folder (the single source of truth): ``schemas/<name>.json``.
Adding a message type means adding a file there, with ``"$id":
"https://sensorimotor.example/schemas/<name>.json"``, a ``title`` and a
``description`` (a test checks all three); :func:`validate` then knows it, and
other schemas may refer to it as ``{"$ref": "<name>.json"}``.
Messages are parsed strictly (:func:`loads`): NaN, Infinity and numbers too large
for a float are refused, so a body that validates holds only finite numbers.
"""

from __future__ import annotations

import copy
import functools
import json
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import jsonschema_rs
import pydantic_core

from sensorimotor import strict_json
from sensorimotor.service.errors import InvalidMessageError

SCHEMA_DIR_ENV = "SENSORIMOTOR_SCHEMA_DIR"
SCHEMA_BASE_URI = "https://sensorimotor.example/schemas/"
MAX_MESSAGE_CHARS = 300
"""Longest validation message in an error reply."""


# -- where the schemas are -------------------------------------------------------------------
def schema_dir() -> Path:
    """The folder of the JSON Schemas.

    Looked for, in order: ``$SENSORIMOTOR_SCHEMA_DIR``; ``sensorimotor/schemas/`` of an
    installed package (pyproject maps ``schemas/`` there); ``schemas/`` beside the source
    tree (where ``shared/`` is the package).
    """
    env = os.environ.get(SCHEMA_DIR_ENV)
    candidates = [Path(env)] if env else []
    package = Path(__file__).resolve().parent.parent
    candidates += [package / "schemas", package.parent / "schemas"]
    for candidate in candidates:
        if (candidate / "error.json").is_file():
            return candidate
    raise FileNotFoundError(
        "the JSON Schemas of sensorimotor were not found (looked in "
        + ", ".join(map(str, candidates)) + f"); set {SCHEMA_DIR_ENV} to the schemas/ folder")


def schema_names() -> list[str]:
    """Names of every message type (the schema file names without ``.json``)."""
    return sorted(p.stem for p in schema_dir().glob("*.json"))


@functools.cache
def load_schema(name: str) -> dict[str, Any]:
    """The JSON Schema of message type ``name`` (do not modify the returned dict)."""
    path = schema_dir() / f"{name}.json"
    if not path.is_file():
        raise KeyError(f"no schema named {name!r}; known: {', '.join(schema_names())}")
    return json.loads(path.read_text())


@functools.cache
def _registry() -> jsonschema_rs.Registry:
    return jsonschema_rs.Registry([(load_schema(n)["$id"], load_schema(n))
                                   for n in schema_names()])


@functools.cache
def validator(name: str) -> jsonschema_rs.Validator:
    """A compiled validator for message type ``name`` (jsonschema-rs: about 1 us a message).

    NaN and infinities are not numbers for it, and JSON booleans are not numbers either.
    """
    return jsonschema_rs.validator_for(load_schema(name), registry=_registry())


# -- validation ------------------------------------------------------------------------------
def format_path(path: Iterable[Any], prefix: str = "") -> str | None:
    """Write a JSON path like ``queries[3].x[2]`` (None for the document itself)."""
    text = prefix
    for part in path:
        text += f"[{part}]" if isinstance(part, int) else (f".{part}" if text else str(part))
    return text or None


def validate(name: str, document: Any, *, where: str = "") -> Any:
    """Check ``document`` against schema ``name``; return it, or raise :class:`InvalidMessageError`.

    The error names the first fault and where it is (``where`` prefixes the path).
    """
    check = validator(name)
    try:
        if check.is_valid(document):
            return document
    except ValueError as exc:  # jsonschema-rs: a recursion limit, or text it cannot encode
        raise _unreadable(name, exc, where) from None
    _refuse_overlong(name, document, where)
    try:
        errors = []
        for error in check.iter_errors(document):
            errors.append(error)
            if len(errors) == 10:
                break
    except ValueError as exc:
        raise _unreadable(name, exc, where) from None
    details = [{"where": format_path(e.instance_path, where), "message": _short(e.message)}
               for e in errors]
    first = errors[0]
    raise InvalidMessageError(f"does not follow schema {name!r}: {_short(first.message)}",
                              where=format_path(first.instance_path, where), details=details)


def _unreadable(name: str, exc: ValueError, where: str) -> InvalidMessageError:
    """jsonschema-rs could not walk the document: a recursion limit, or text it cannot encode."""
    reason = ("a string is not Unicode (a lone surrogate)" if "encode" in str(exc)
              else "the document is nested too deeply to check")
    return InvalidMessageError(f"does not follow schema {name!r}: {reason} ({exc})",
                               where=where or None)


@functools.cache
def _length_limits(name: str) -> tuple[tuple[str, int], ...]:
    """(property, maxItems) of the top-level arrays of schema ``name`` that have a limit."""
    properties = load_schema(name).get("properties", {})
    return tuple((key, sub["maxItems"]) for key, sub in properties.items()
                 if isinstance(sub, dict) and "maxItems" in sub)


def _refuse_overlong(name: str, document: Any, where: str) -> None:
    """Refuse a top-level array beyond its ``maxItems`` before the validator does: its error
    converts the whole faulty value (measured: 8-10 s for a batch of 5 million queries)."""
    if not isinstance(document, dict):
        return
    for key, limit in _length_limits(name):
        value = document.get(key)
        if isinstance(value, list) and len(value) > limit:
            raise InvalidMessageError(
                f"does not follow schema {name!r}: {key} has {len(value)} items, more than "
                f"{limit}", where=format_path([key], where))


def _short(message: str, limit: int = MAX_MESSAGE_CHARS) -> str:
    """A validator message cut to ``limit`` characters (it quotes the faulty value whole,
    which for a huge array would make the error reply as large as the request)."""
    return message if len(message) <= limit else message[:limit - 3] + "..."


def is_valid(name: str, document: Any) -> bool:
    """Whether ``document`` follows schema ``name``."""
    return validator(name).is_valid(document)


# -- strict JSON -----------------------------------------------------------------------------
def loads(raw: bytes | str | None) -> Any:
    """Parse a JSON message strictly (:mod:`sensorimotor.strict_json`); None or empty gives None.

    Raises
    ------
    InvalidMessageError
        The input is not UTF-8 JSON, or holds NaN/Infinity or a number beyond float range.
    """
    if raw is None or len(raw) == 0:
        return None
    try:
        return strict_json.loads(raw)
    except strict_json.StrictJSONError as exc:
        raise InvalidMessageError(str(exc)) from exc


def dumps(document: Any) -> bytes:
    """Serialise a message compactly; NaN and infinities are refused (ValueError).

    pydantic-core writes it (about 7 us for a completion reply, against 100 us for the
    standard library); the standard library takes over when the output holds a NaN or
    Infinity token (or the text does), or for what pydantic-core cannot write (lone
    surrogates), and then raises on a non-finite number.
    """
    try:
        out = pydantic_core.to_json(document, inf_nan_mode="constants")
    except (ValueError, TypeError):
        pass
    else:
        if b"NaN" not in out and b"Infinity" not in out:
            return out
    return json.dumps(document, separators=(",", ":"), allow_nan=False).encode()


def stamp(time_ns: int) -> dict[str, int]:
    """A ``time`` message (``{sec, nsec}``) from nanoseconds since the epoch."""
    return {"sec": time_ns // 1_000_000_000, "nsec": time_ns % 1_000_000_000}


# -- one self-contained schema per message type (for recorders, Foxglove) --------------------
def bundled_schema(name: str) -> dict[str, Any]:
    """Schema ``name`` with every schema it refers to copied into its ``$defs``.

    The result has no reference outside itself, as a recording's channel schema needs.
    """
    root = copy.deepcopy(load_schema(name))
    defs = root.setdefault("$defs", {})
    pending = _rewrite_refs(root, "", name)
    done: set[str] = set()
    while pending:
        other = pending.pop()
        if other in done or other == name:
            continue
        done.add(other)
        embedded = copy.deepcopy(load_schema(other))
        for key in ("$schema", "$id"):
            embedded.pop(key, None)
        pending |= _rewrite_refs(embedded, f"/$defs/{_def_name(other)}", name)
        defs[_def_name(other)] = embedded
    return root


def _def_name(name: str) -> str:
    return f"sensorimotor.{name}"


def _rewrite_refs(node: Any, local_prefix: str, root: str) -> set[str]:
    """Point every ``$ref`` of ``node`` inside the bundle of schema ``root`` (a reference
    back to ``root`` is to the bundle itself); return the schemas it needs."""
    needed: set[str] = set()
    if isinstance(node, dict):
        ref = node.get("$ref")
        if isinstance(ref, str):
            target, _, fragment = ref.partition("#")
            if target:
                other = target.removeprefix(SCHEMA_BASE_URI).removesuffix(".json")
                if other == root:
                    node["$ref"] = f"#{fragment}"
                else:
                    needed.add(other)
                    node["$ref"] = f"#/$defs/{_def_name(other)}{fragment}"
            else:
                node["$ref"] = f"#{local_prefix}{fragment}"
        for key, value in node.items():
            if key != "$ref":
                needed |= _rewrite_refs(value, local_prefix, root)
    elif isinstance(node, list):
        for item in node:
            needed |= _rewrite_refs(item, local_prefix, root)
    return needed
