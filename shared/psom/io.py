"""Save and load PSOMs as portable JSON documents.

The document is the same one the gateway takes in ``PUT /v1/models/{name}``::

    {"format": "sensorimotor.psom", "version": 1,
     "nodes": [[axis-0 node positions], ...],          # d lists
     "prototypes": [[D floats], ...],                   # N rows, C order of the grid
     "dims": ["theta1", ...] or null,
     "options": {"margin": 0.1, "n_starts": 1, "max_iter": 100, "bounds": null}}

Numbers are written with Python's shortest round-trip repr, so a save/load cycle
reproduces every float exactly. ``options`` and ``dims`` may be omitted.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping
from pathlib import Path

from sensorimotor.psom.errors import ModelFormatError
from sensorimotor.psom.model import PSOM

FORMAT = "sensorimotor.psom"
VERSION = 1
_OPTION_KEYS = {"margin", "n_starts", "max_iter", "bounds"}


def to_dict(psom: PSOM) -> dict:
    """The PSOM as a JSON-ready dict."""
    return {
        "format": FORMAT,
        "version": VERSION,
        "nodes": [t.tolist() for t in psom.nodes],
        "prototypes": psom._prototypes().tolist(),
        "dims": None if psom.dims_ is None else list(psom.dims_),
        "options": {"margin": psom.margin, "n_starts": psom.n_starts,
                    "max_iter": psom.max_iter, "bounds": _json_bounds(psom.bounds)},
    }


def _json_bounds(bounds) -> list | None:
    """``bounds`` with open sides (None or +-inf) as null: JSON has no infinity."""
    if bounds is None:
        return None
    return [[None if b is None or math.isinf(float(b)) else float(b) for b in pair]
            for pair in bounds]


def from_dict(doc: Mapping) -> PSOM:
    """Build a fitted PSOM from a document.

    Raises :class:`ModelFormatError` if ``doc`` is not a model document, and the
    :class:`PSOMError` subclass of the check that fails (``GridError``,
    ``PrototypeError``, ...) if its nodes, prototypes or options are not valid.
    """
    if not isinstance(doc, Mapping):
        raise ModelFormatError("a model document must be a JSON object")
    if doc.get("format", FORMAT) != FORMAT:
        raise ModelFormatError(f"not a {FORMAT} document (format={doc.get('format')!r})")
    if doc.get("version", VERSION) != VERSION:
        raise ModelFormatError(f"unsupported {FORMAT} version {doc.get('version')!r}")
    missing = [k for k in ("nodes", "prototypes") if k not in doc]
    if missing:
        raise ModelFormatError(f"model document lacks {missing}")
    options = doc.get("options") or {}
    if not isinstance(options, Mapping) or set(options) - _OPTION_KEYS:
        raise ModelFormatError(f"options may only hold {sorted(_OPTION_KEYS)}")
    options = {k: v for k, v in options.items() if v is not None}
    return PSOM(doc["nodes"], **options).fit(doc["prototypes"], dims=doc.get("dims"))


def save(psom: PSOM, path) -> None:
    """Write the PSOM's document to ``path`` (strict JSON: no NaN or infinity)."""
    Path(path).write_text(json.dumps(to_dict(psom), allow_nan=False))


def load(path) -> PSOM:
    """Read a PSOM written by :func:`save`."""
    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ModelFormatError(f"{path}: not JSON ({exc})") from None
    except OSError as exc:
        raise ModelFormatError(f"cannot read {path}: {exc.strerror or exc}") from None
    return from_dict(doc)


def content_hash(psom: PSOM) -> str:
    """``sha256:<hex>`` of everything that decides the model's answers.

    The numbers, the names and the search options (margin, bounds, starts, iterations):
    two models hash equal exactly when they complete every query alike, so a cache keyed
    by the hash (the PSOM server's batch processes) never serves a replaced model.
    """
    doc = to_dict(psom)
    canonical = json.dumps({k: doc[k] for k in ("nodes", "prototypes", "dims", "options")},
                           separators=(",", ":"), sort_keys=True)
    return "sha256:" + hashlib.sha256(canonical.encode()).hexdigest()
