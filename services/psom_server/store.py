"""The served models: built-ins, uploads, and the folder that makes changes survive a restart.

On disk (the models folder):

- ``<name>.psom.json``: an uploaded model (the ``sensorimotor.psom`` document).

Built-in models are read-only: the arm simulator, the attention service and the demos
depend on them, so replacing or deleting one is refused (409), and an upload goes under
a name of its own. (Earlier versions let a built-in be replaced, or deleted with a
``<name>.deleted`` file; such files are skipped at load with a warning.)

Readers never wait for writers: the name -> model mapping is replaced as a whole
(copy on write), so a completion that has looked its model up keeps using it even
while an upload replaces that name, and the next lookup sees the new one. Writers
(upload, delete) are serialised and update memory and disk in the same order.
"""

from __future__ import annotations

import functools
import importlib
import logging
import os
import pickle
import tempfile
import threading
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sensorimotor.errors import SensorimotorError
from sensorimotor.psom import PSOM
from sensorimotor.service import messages
from sensorimotor.service.errors import InvalidMessageError
from sensorimotor.service.keys import is_valid_name
from sensorimotor_services.psom_server.errors import (
    BuiltinModelError,
    ModelRejectedError,
    UnknownModelError,
)
from sensorimotor_services.psom_server.settings import ModelLimits

log = logging.getLogger("sensorimotor.service.psom.store")

BUILTIN_MODULE = "sensorimotor.models.builtin"
MODEL_SUFFIX = ".psom.json"
MAX_PROTOTYPE_MAGNITUDE = 1e100
"""Largest prototype value: squared distances of larger ones overflow a float."""
LEGACY_DELETED_SUFFIX = ".deleted"  # tombstones of earlier versions, ignored


@dataclass(frozen=True)
class ServedModel:
    """A model as served: the fitted PSOM and what the ``model-info`` message says of it."""

    name: str
    psom: PSOM
    source: str  # "builtin" or "uploaded"
    dims: tuple[str, ...]
    content_hash: str
    index: Mapping[str, int] = field(repr=False)

    @classmethod
    def of(cls, name: str, psom: PSOM, source: str) -> ServedModel:
        dims = tuple(psom.dims_)
        return cls(name, psom, source, dims, psom.content_hash(),
                   {n: i for i, n in enumerate(dims)})

    def info(self) -> dict[str, Any]:
        """The ``model-info`` message."""
        return {"name": self.name, "intrinsic_dim": self.psom.d,
                "embedding_dim": self.psom.D, "grid_shape": list(self.psom.grid_shape),
                "dims": list(self.dims), "n_nodes": int(np.prod(self.psom.grid_shape)),
                "content_hash": self.content_hash, "source": self.source}

    @functools.cached_property
    def work_per_start(self) -> float:
        """:func:`model_work` of one start (computed once: the limits check of every query
        needs it)."""
        return model_work(self.psom, 1)

    @functools.cached_property
    def pickled(self) -> bytes:
        """The PSOM pickled once, for the batch processes."""
        return pickle.dumps(self.psom, protocol=pickle.HIGHEST_PROTOCOL)


def builtin_factories() -> dict[str, Callable[[], PSOM]]:
    """The built-in model factories, or none if that module is not installed (yet)."""
    try:
        module = importlib.import_module(BUILTIN_MODULE)
    except ImportError as exc:
        log.warning("no built-in models: %s", exc)
        return {}
    return dict(module.BUILTIN_MODELS)


def check_name(name: str) -> str:
    """Return ``name`` if it can name a model, else raise a 422 error."""
    if not is_valid_name(name):
        raise ModelRejectedError(
            f"{name!r} cannot name a model: use 1 to 64 letters, digits, '_', '.' or '-', "
            "starting with a letter or digit", where="name")
    return name


def build_model(document: Any, limits: ModelLimits) -> PSOM:
    """Check an uploaded document against ``limits`` and fit the PSOM it describes.

    Raises
    ------
    ModelRejectedError
        The document breaks the ``model-upload`` schema, is too large, degenerate
        (all prototypes equal), or the PSOM refuses it (the message says why).
    """
    try:
        messages.validate("model-upload", document)
    except InvalidMessageError as exc:
        raise ModelRejectedError(exc.message, where=exc.where, details=exc.details) from None
    options = _whole_counts(document.get("options") or {})
    document = {**document, "options": options}
    _check_limits(document["nodes"], document["prototypes"], options, limits)
    _check_values(np.asarray(document["prototypes"], dtype=float))
    dims = _dims(document.get("dims"), len(document["prototypes"][0]))
    try:
        psom = PSOM.from_dict({**document, "dims": dims})
    except SensorimotorError as exc:
        raise ModelRejectedError(str(exc)) from None
    except (TypeError, ValueError) as exc:
        raise ModelRejectedError(f"not a usable PSOM document: {exc}") from None
    work = model_work(psom)
    if work > limits.max_work:
        raise ModelRejectedError(
            f"a completion on this model could take {work:.3g} work units (nodes x D x (d+1) x "
            f"max_iter x n_starts), over the limit of {limits.max_work:.3g} (some seconds): "
            "use a smaller grid, fewer dimensions, a lower max_iter or fewer n_starts",
            where="options" if options else "nodes")
    return psom


def _whole_counts(options: dict) -> dict:
    """``options`` with a count written 2.0 taken as 2, as JSON (and its Schema) mean it; a
    completion query's ``n_starts`` is read the same way."""
    return {k: int(v) if k in ("n_starts", "max_iter") and isinstance(v, float)
            and v.is_integer() else v for k, v in options.items()}


def _dims(dims: list[str] | None, D: int) -> list[str]:
    """The names of the D dimensions (default ``x0, x1, ...``); refuse a wrong count or repeats."""
    if dims is None:
        return [f"x{i}" for i in range(D)]
    if len(dims) != D:
        raise ModelRejectedError(f"{len(dims)} names for {D} dimensions: give one per "
                                 "prototype column", where="dims")
    repeated = sorted(n for n, count in Counter(dims).items() if count > 1)
    if repeated:
        raise ModelRejectedError(f"dimension names must be unique; repeated: {repeated}",
                                 where="dims")
    return dims


def _check_limits(nodes: list, prototypes: list, options: dict, limits: ModelLimits) -> None:
    """Refuse a grid, embedding or search options beyond ``limits``, or mismatched sizes."""
    d = len(nodes)
    n_nodes = int(np.prod([len(axis) for axis in nodes], dtype=np.float64))
    D = len(prototypes[0])
    if d > limits.max_axes:
        raise ModelRejectedError(f"{d} grid axes; at most {limits.max_axes} are served",
                                 where="nodes")
    if n_nodes > limits.max_nodes:
        raise ModelRejectedError(f"{n_nodes} grid nodes; at most {limits.max_nodes} are served",
                                 where="nodes")
    if D > limits.max_embedding_dim:
        raise ModelRejectedError(f"embedding dimension {D}; at most {limits.max_embedding_dim}",
                                 where="prototypes[0]")
    if n_nodes * D > limits.max_values:
        raise ModelRejectedError(f"{n_nodes} x {D} prototype values; at most "
                                 f"{limits.max_values}", where="prototypes")
    if len(prototypes) != n_nodes:
        raise ModelRejectedError(f"the grid {[len(a) for a in nodes]} has {n_nodes} nodes but "
                                 f"{len(prototypes)} prototypes were given", where="prototypes")
    bad_row = next((i for i, row in enumerate(prototypes) if len(row) != D), None)
    if bad_row is not None:
        raise ModelRejectedError(f"every prototype must have {D} numbers like the first",
                                 where=f"prototypes[{bad_row}]")
    if int(options.get("max_iter") or 1) > limits.max_iter:
        raise ModelRejectedError(f"max_iter at most {limits.max_iter}", where="options.max_iter")
    if int(options.get("n_starts") or 1) > limits.max_n_starts:
        raise ModelRejectedError(f"n_starts at most {limits.max_n_starts}",
                                 where="options.n_starts")


def _check_values(W: np.ndarray) -> None:
    """Refuse prototypes (N, D) too large to complete on, or all the same."""
    if np.abs(W).max() > MAX_PROTOTYPE_MAGNITUDE:
        row = int(np.flatnonzero(np.abs(W).max(axis=1) > MAX_PROTOTYPE_MAGNITUDE)[0])
        raise ModelRejectedError(
            f"prototype values must lie within +-{MAX_PROTOTYPE_MAGNITUDE:g}: larger ones "
            "overflow every completion (rescale the dimension)", where=f"prototypes[{row}]")
    if np.ptp(W, axis=0).max() == 0.0:
        raise ModelRejectedError("degenerate model: every prototype is the same vector",
                                 where="prototypes")


def completion_work(n_nodes: int, D: int, d: int, max_iter: int, n_starts: int) -> float:
    """Worst-case work of one completion: every start runs ``max_iter`` Levenberg-Marquardt
    iterations, each touching every prototype value and its ``d`` derivatives."""
    return float(n_nodes) * D * (d + 1) * max_iter * n_starts


def model_work(psom: PSOM, n_starts: int | None = None) -> float:
    """:func:`completion_work` of a fitted PSOM (its own ``n_starts`` unless given)."""
    return completion_work(int(np.prod(psom.grid_shape)), psom.D, psom.d, psom.max_iter,
                           psom.n_starts if not n_starts else n_starts)


class ModelStore:
    """Thread-safe name -> :class:`ServedModel` mapping, persisted in ``folder``.

    Parameters
    ----------
    folder : Path or None
        The models folder; None keeps changes in memory only.
    builtins : mapping of name -> factory
        Built-in models, built at :meth:`load`.
    limits : ModelLimits
        What an upload may be.
    """

    def __init__(self, folder: Path | None, builtins: Mapping[str, Callable[[], PSOM]],
                 limits: ModelLimits | None = None) -> None:
        self.folder = folder
        self.builtins = dict(builtins)
        self.limits = limits or ModelLimits()
        self._models: dict[str, ServedModel] = {}
        self._write = threading.Lock()

    # -- reading (lock-free) --------------------------------------------------------------------
    def get(self, name: str) -> ServedModel:
        model = self._models.get(name)
        if model is None:
            raise UnknownModelError(name, sorted(self._models))
        return model

    def all(self) -> list[ServedModel]:
        models = self._models
        return [models[n] for n in sorted(models)]

    def names(self) -> list[str]:
        return sorted(self._models)

    # -- loading --------------------------------------------------------------------------------
    def load(self) -> None:
        """Build the built-ins, then add the folder's uploads (never over a built-in)."""
        models: dict[str, ServedModel] = {}
        for name, factory in self.builtins.items():
            try:
                models[name] = ServedModel.of(name, factory(), "builtin")
            except (SensorimotorError, ValueError, RuntimeError, ImportError) as exc:
                log.warning("built-in model %s could not be built: %s", name, exc)
        if self.folder is not None:
            self.folder.mkdir(parents=True, exist_ok=True)
            for path in sorted(self.folder.glob(f"*{LEGACY_DELETED_SUFFIX}")):
                log.warning("ignored %s: built-in models can no longer be deleted, so %s is "
                            "served (remove the file to silence this)", path,
                            path.name[:-len(LEGACY_DELETED_SUFFIX)])
            for path in sorted(self.folder.glob(f"*{MODEL_SUFFIX}")):
                name = path.name[:-len(MODEL_SUFFIX)]
                if name in self.builtins:
                    log.warning("skipped the stored model %s: %r is a built-in's name; rename "
                                "the file to serve it under a name of its own", path, name)
                    continue
                try:
                    document = messages.loads(path.read_bytes())
                    models[name] = ServedModel.of(check_name(name),
                                                  build_model(document, self.limits), "uploaded")
                except (SensorimotorError, OSError) as exc:
                    log.warning("skipped the stored model %s: %s", path, exc)
        self._models = models

    # -- writing --------------------------------------------------------------------------------
    def put(self, name: str, document: Any) -> tuple[ServedModel, bool]:
        """Add or replace model ``name``; returns the served model and whether it is new."""
        check_name(name)
        if name in self.builtins:
            raise BuiltinModelError(name, "replaced")
        model = ServedModel.of(name, build_model(document, self.limits), "uploaded")
        with self._write:
            created = name not in self._models
            if self.folder is not None:
                _write_atomic(self.folder / f"{name}{MODEL_SUFFIX}",
                              messages.dumps(model.psom.to_dict()))
            self._models = {**self._models, name: model}
        return model, created

    def delete(self, name: str) -> None:
        """Remove the uploaded model ``name`` (from the folder too)."""
        with self._write:
            model = self.get(name)
            if model.source == "builtin":
                raise BuiltinModelError(name, "deleted")
            if self.folder is not None:
                (self.folder / f"{name}{MODEL_SUFFIX}").unlink(missing_ok=True)
            models = dict(self._models)
            del models[model.name]
            self._models = models


def _write_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` so that a crash leaves the old file or the new one."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
