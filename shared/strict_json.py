"""Strict JSON parsing, shared by the services (every request) and the recorder (every message).

Strict means what a JSON reader elsewhere (a browser, Foxglove, ``jq``) would also accept:
UTF-8, no NaN or Infinity, and no number beyond the range of a 64-bit float (Python's
parser turns ``1e400`` into ``inf`` silently).

The fast path is pydantic-core's parser (it refuses NaN and Infinity; a completion request
parses in ~3 us against ~20 us for the standard library with a callback per number); a text
with a number that could overflow a float, or one the fast parser refuses, goes through the
standard library's parser with checks, which also says what is wrong.
"""

from __future__ import annotations

import json
import re
from typing import Any

import pydantic_core

from sensorimotor.errors import InvalidInputError

MAX_INT_DIGITS = 308
"""Longest integer accepted (a longer one is beyond float range)."""


def _number_classes() -> bytes:
    table = bytearray(b" " * 256)
    for digit in b"0123456789":
        table[digit] = ord("0")
    table[ord("e")] = table[ord("E")] = ord("e")
    table[ord("+")] = ord("+")
    return bytes(table)


# A number that may overflow a float (pydantic-core turns it into inf silently): a digit
# before a positive exponent of 3+ digits, or 300+ digits in a row. Found by mapping every
# byte to its class and searching substrings: a regular expression took 40-55 us to scan
# a 3 KB message (measured), this takes ~3 us. Inside strings such runs are rare, and a
# match only sends the text the slow (checked) way.
_CLASSES = _number_classes()
_RISKY = (b"0e000", b"0e+000", b"0" * 300)


def _may_overflow(raw: bytes) -> bool:
    classes = raw.translate(_CLASSES)
    return any(pattern in classes for pattern in _RISKY)


class StrictJSONError(InvalidInputError):
    """The text is not strict JSON; the message says what is wrong."""


def loads(raw: bytes | str) -> Any:
    """Parse ``raw`` strictly.

    Raises
    ------
    StrictJSONError
        Not UTF-8 JSON, NaN/Infinity, a number beyond float range, or nested too deeply.
    """
    if isinstance(raw, str):
        raw = raw.encode("utf-8", "surrogatepass")
    document = _UNPARSED
    if not _may_overflow(raw):
        try:
            document = pydantic_core.from_json(raw, allow_inf_nan=False)
        except ValueError:
            pass  # the checked parser below gives the reason
    if document is _UNPARSED:
        document = _loads_checked(raw)
    if _SURROGATE_ESCAPE.search(raw) and _SURROGATE_ESCAPE.search(_SURROGATE_PAIR.sub(b"", raw)):
        _refuse_lone_surrogates(document, "")  # rare: a lone one (or text that reads like it)
    return document


_UNPARSED = object()
# A \uD800-\uDFFF escape: half of a pair (one character, fine) or a lone surrogate, which
# is not Unicode: no UTF-8 writer (the replies', the recorder's) can write it back. The
# search costs 0.3 us on a completion request, 30 us on a 60 KB camera image (15 % of its
# parse; measured, faster than a plain ``in`` test).
_SURROGATE_ESCAPE = re.compile(rb"\\u[dD][89a-fA-F]")
# A whole pair (an emoji as Python's json.dumps writes it): removed before looking again, so
# that only a lone half walks the document (for its path).
_SURROGATE_PAIR = re.compile(rb"\\u[dD][89abAB][0-9a-fA-F]{2}\\u[dD][c-fC-F][0-9a-fA-F]{2}")


def _refuse_lone_surrogates(node: Any, path: str) -> None:
    if isinstance(node, str):
        _check_text(node, path)
    elif isinstance(node, dict):
        for key, value in node.items():
            _check_text(key, f"a key of {path}" if path else "a key")
            _refuse_lone_surrogates(value, f"{path}.{key}" if path else key)
    elif isinstance(node, list):
        for i, value in enumerate(node):
            _refuse_lone_surrogates(value, f"{path}[{i}]")


def _check_text(text: str, path: str) -> None:
    try:
        text.encode("utf-8")
    except UnicodeEncodeError as exc:
        where = f" (in {path})" if path else ""
        raise StrictJSONError(
            f"a string holds the lone surrogate \\u{ord(text[exc.start]):04x}{where}, which is "
            "not Unicode: escape whole characters (a surrogate pair) or send UTF-8") from None


def _reject_constant(token: str) -> Any:
    raise StrictJSONError(f"{token} is not a number: JSON numbers must be finite")


def _finite_float(token: str) -> float:
    value = float(token)
    if value in (float("inf"), float("-inf")):
        raise StrictJSONError(f"{token[:40]} is too large for a 64-bit float")
    return value


def _bounded_int(token: str) -> int:
    if len(token.lstrip("-")) > MAX_INT_DIGITS:
        raise StrictJSONError(f"the integer {token[:20]}... is too large for a 64-bit float")
    return int(token)


def _loads_checked(raw: bytes) -> Any:
    try:
        text = raw.decode("utf-8")  # json.loads would guess UTF-16/32 from bytes
    except UnicodeDecodeError as exc:
        raise StrictJSONError(f"the body is not UTF-8 text: {exc}") from None
    try:
        return json.loads(text, parse_constant=_reject_constant, parse_float=_finite_float,
                          parse_int=_bounded_int)
    except StrictJSONError:
        raise
    except ValueError as exc:
        raise StrictJSONError(f"the body is not valid JSON: {exc}") from exc
    except RecursionError as exc:
        raise StrictJSONError("the body is nested too deeply") from exc
