"""Compare a replayed reply with the recorded one.

The rules, applied recursively to JSON values:

1. Numbers (never booleans) match when ``|actual - expected| <= atol + rtol *
   |expected|`` (numpy's ``isclose`` rule); NaN matches NaN and an infinity matches the
   same infinity. Two integers (counts, HTTP statuses, iterations) must be equal: no
   tolerance makes a 201 match a 200 (``ignore`` a field that may vary).
2. Everything else must be equal exactly: strings, booleans, ``null``, the type of
   each value (a boolean never matches a number, ``null`` never matches ``0``).
3. Objects must have the same keys; arrays the same length, compared in order.
4. Fields that legitimately vary from run to run are compared for presence only:
   an object key whose name matches one of the ``ignore`` patterns (shell-style,
   e.g. ``"*_time"``) has its value skipped. The defaults,
   :data:`VARYING_FIELDS`, are the time stamps and durations the services add
   (request/reply times, latencies) and nothing that a model computes.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from fnmatch import fnmatchcase
from typing import Any

VARYING_FIELDS: tuple[str, ...] = (
    "request_time", "reply_time", "log_time", "publish_time", "stamp", "timestamp",
    "latency_ms", "latency_s", "elapsed_ms", "elapsed_s", "duration_ms",
)
"""Object keys whose values are not compared by default (times and durations)."""

DEFAULT_RTOL = 1e-6
DEFAULT_ATOL = 1e-9


@dataclass(frozen=True)
class Difference:
    """One place where actual and expected disagree.

    ``path`` is a JSONPath-like location (``$.results[3].x[2]``).
    """

    path: str
    expected: Any
    actual: Any
    reason: str

    def __str__(self) -> str:
        if isinstance(self.expected, str) and isinstance(self.actual, str):
            expected, actual = _around_first_difference(self.expected, self.actual)
        else:
            expected, actual = _short(self.expected), _short(self.actual)
        return f"{self.path}: {self.reason} (recorded {expected}, replayed {actual})"

    def as_dict(self) -> dict[str, Any]:
        return {"path": self.path, "reason": self.reason,
                "expected": self.expected, "actual": self.actual}


@dataclass(frozen=True)
class Tolerance:
    """Numeric tolerance and the keys whose values are not compared."""

    rtol: float = DEFAULT_RTOL
    atol: float = DEFAULT_ATOL
    ignore: tuple[str, ...] = VARYING_FIELDS

    def close(self, expected: float, actual: float) -> bool:
        if math.isnan(expected) or math.isnan(actual):
            return math.isnan(expected) and math.isnan(actual)
        if math.isinf(expected) or math.isinf(actual):
            return expected == actual
        return abs(actual - expected) <= self.atol + self.rtol * abs(expected)

    def ignored(self, key: str) -> bool:
        return any(fnmatchcase(key, pattern) for pattern in self.ignore)


def compare(expected: Any, actual: Any, tolerance: Tolerance | None = None,
            *, path: str = "$") -> list[Difference]:
    """All differences between two JSON values under the module's rules."""
    return list(_diff(expected, actual, tolerance or Tolerance(), path))


def _diff(expected: Any, actual: Any, tol: Tolerance, path: str) -> Iterator[Difference]:
    if type(expected) is int and type(actual) is int:
        if expected != actual:
            yield Difference(path, expected, actual, "integers differ")
    elif _is_number(expected) and _is_number(actual):
        if not tol.close(float(expected), float(actual)):
            yield Difference(path, expected, actual, _number_reason(expected, actual, tol))
    elif type(expected) is not type(actual) and not (_is_number(expected)
                                                      and _is_number(actual)):
        yield Difference(path, expected, actual,
                         f"type {_kind(expected)} became {_kind(actual)}")
    elif isinstance(expected, dict):
        yield from _diff_objects(expected, actual, tol, path)
    elif isinstance(expected, list):
        if len(expected) != len(actual):
            yield Difference(path, len(expected), len(actual),
                             f"array length {len(expected)} became {len(actual)}")
        else:
            for i, (e, a) in enumerate(zip(expected, actual, strict=True)):
                yield from _diff(e, a, tol, f"{path}[{i}]")
    elif expected != actual:
        yield Difference(path, expected, actual, "value differs")


def _diff_objects(expected: dict, actual: dict, tol: Tolerance,
                  path: str) -> Iterator[Difference]:
    for key in _ordered(expected, actual):
        where = f"{path}.{key}"
        if key not in actual:
            yield Difference(where, expected[key], None, "missing in replay")
        elif key not in expected:
            yield Difference(where, None, actual[key], "not in recording")
        elif not tol.ignored(key):
            yield from _diff(expected[key], actual[key], tol, where)


def _ordered(expected: dict, actual: dict) -> Iterable[str]:
    return list(expected) + [k for k in actual if k not in expected]


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _number_reason(expected: Any, actual: Any, tol: Tolerance) -> str:
    try:
        delta = abs(float(actual) - float(expected))
    except OverflowError:
        return "numbers differ"
    return f"differs by {delta:.3g} > atol {tol.atol:g} + rtol {tol.rtol:g} * |recorded|"


def _kind(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "boolean"
    if _is_number(value):
        return "number"
    return {str: "string", list: "array", dict: "object"}.get(type(value), type(value).__name__)


def _short(value: Any, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _around_first_difference(expected: str, actual: str, width: int = 50) -> tuple[str, str]:
    """Both strings cut to a window around their first difference (a long message that
    differs near its end would otherwise show the same prefix twice)."""
    first = next((i for i, (a, b) in enumerate(zip(expected, actual, strict=False)) if a != b),
                 min(len(expected), len(actual)))
    start = max(0, first - width // 2)

    def cut(text: str) -> str:
        window = text[start:start + width]
        return ("..." if start else "") + repr(window)[1:-1] + (
            "..." if start + width < len(text) else "")

    return f'"{cut(expected)}"', f'"{cut(actual)}"'
