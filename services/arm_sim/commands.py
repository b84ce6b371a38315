"""Joint commands of the arm simulator: the queue they wait in, and what a refusal says.

A command is parsed strictly (:func:`sensorimotor.service.messages.loads`, as the fk and move
queryables parse theirs). Only when that fails, or to refuse a command without parsing it, is
it parsed leniently (:func:`lenient`): to name the refused number and echo the caller's id.
"""

from __future__ import annotations

import json
import math
import threading
from collections import deque
from dataclasses import dataclass
from typing import Any

from sensorimotor.service.errors import InvalidMessageError
from sensorimotor.strict_json import MAX_INT_DIGITS

ECHO_BYTES = 2048
"""Largest command echoed in a refusal as it came (and parsed leniently for its id); a
larger one is echoed as cut text."""


class InvalidJointsError(InvalidMessageError):
    """A joint command the simulator refuses (limits, NaN/inf, length, speed)."""

    code = "invalid_joints"


class CommandQueue:
    """The joint commands waiting to be applied, oldest first, at most ``capacity``.

    A newer command for an arm supersedes an older one (the arm heads for the latest target
    at once), so when the queue is full a new command drops the oldest one waiting for the
    same key (latest wins; the dropped one is neither applied nor refused). Only when no
    command for that key waits does :meth:`put` refuse the new one (it returns False): it
    would otherwise drop another arm's latest target.
    """

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self.dropped = 0
        self._items: deque[tuple[str, bytes]] = deque()
        self._ready = threading.Condition()

    def put(self, key: str, raw: bytes) -> bool:
        """Queue a command; False if the queue is full of other keys' commands."""
        with self._ready:
            if len(self._items) >= self.capacity and not self._drop_oldest(key):
                return False
            self._items.append((key, raw))
            self._ready.notify()
            return True

    def get(self, timeout: float) -> tuple[str, bytes] | None:
        """The oldest command, or None if none comes within ``timeout`` seconds."""
        with self._ready:
            if not self._ready.wait_for(lambda: self._items, timeout):
                return None
            return self._items.popleft()

    def _drop_oldest(self, key: str) -> bool:
        for i, (queued, _) in enumerate(self._items):
            if queued == key:
                del self._items[i]
                self.dropped += 1
                return True
        return False


@dataclass(frozen=True)
class Refused:
    """A number strict JSON refuses (NaN, an infinity, beyond float range), as written."""

    text: str


def lenient(raw: bytes) -> Any:
    """``raw`` parsed as UTF-8 JSON with the numbers strict JSON refuses kept as
    :class:`Refused`; None if it is larger than :data:`ECHO_BYTES`, not JSON at all, or
    holds a lone surrogate (no refusal could carry it: it is echoed as text then)."""
    if len(raw) > ECHO_BYTES:
        return None
    try:
        body = json.loads(raw.decode("utf-8"), parse_constant=Refused, parse_int=_int,
                          parse_float=_float)
        json.dumps(body, ensure_ascii=False, default=str).encode("utf-8")  # no lone surrogate
    except (ValueError, RecursionError):  # UnicodeDecodeError/EncodeError are ValueErrors
        return None
    return body


def _int(text: str) -> int | Refused:
    return int(text) if len(text.lstrip("-")) <= MAX_INT_DIGITS else Refused(text)


def _float(text: str) -> float | Refused:
    value = float(text)
    return value if math.isfinite(value) else Refused(text)


def located(error: InvalidMessageError, body: Any) -> InvalidMessageError:
    """The strict parser's ``error``, as :class:`InvalidJointsError` at the joint or speed
    that holds a refused number when ``body`` (parsed leniently) has one."""
    if not isinstance(body, dict):
        return error
    joints = body.get("joints")
    places = [(f"joints[{i}]", v) for i, v in enumerate(joints)] if isinstance(joints, list) else []
    places.append(("speed", body.get("speed")))
    for where, value in places:
        if isinstance(value, Refused):
            text = value.text if len(value.text) <= 24 else value.text[:20] + "..."
            return InvalidJointsError(f"{where} is {text}: it must be a finite number within "
                                      "the range of a 64-bit float", where=where)
    return error


def command_id(body: Any) -> str | None:
    """The caller's ``id`` of a command (cut to 128 characters), if it has a string one."""
    ident = body.get("id") if isinstance(body, dict) else None
    return ident[:128] if isinstance(ident, str) else None


def echo(body: Any, raw: bytes) -> Any:
    """The refused command for the refusal message: the parsed command when it is a small
    object of the expected shape (refused numbers written as text), else (also for one
    nested too deeply to walk) its first characters as text."""
    if (len(raw) <= ECHO_BYTES and isinstance(body, dict)
            and all(isinstance(v, (int, float, str, Refused, type(None)))
                    for k, v in body.items() if k != "joints")
            and isinstance(body.get("joints", []), list)
            and all(isinstance(v, (int, float, Refused)) for v in body.get("joints", []))):
        return _jsonable(body)
    text = raw[:ECHO_BYTES].decode("utf-8", "replace")
    return text + ("..." if len(raw) > ECHO_BYTES else "")


def _jsonable(value: Any) -> Any:
    """``value`` with each :class:`Refused` number written as its text."""
    if isinstance(value, Refused):
        return value.text
    if isinstance(value, list):
        return [_jsonable(v) for v in value]
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    return value
