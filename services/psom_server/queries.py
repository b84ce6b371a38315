"""Completion requests -> arrays for the PSOM, and PSOM results -> reply messages.

The checks here name the fault precisely (``queries[3].given.foo``) before the
PSOM's own checks run as a backstop. Both forms of ``completion-request``:

- positional ``{"x": [..., null, ...], "c": [...], "s0": [...]}``: ``c`` defaults to 1
  where x is given and 0 where it is null;
- named ``{"given": {name: value}, "weights": {name: weight}}``: given dimensions
  weigh 1 unless ``weights`` says otherwise; a dimension may have a target and a weight.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from sensorimotor.psom import BatchCompletion
from sensorimotor_services.psom_server.errors import InvalidQueryError
from sensorimotor_services.psom_server.settings import ModelLimits
from sensorimotor_services.psom_server.store import ServedModel


@dataclass
class Prepared:
    """A batch of queries as arrays: X, C (B, D), S0 (B, d) with NaN rows where unset."""

    X: np.ndarray
    C: np.ndarray
    S0: np.ndarray
    n_starts: np.ndarray  # (B,), 0 = the model's default


def prepare(model: ServedModel, queries: list[dict[str, Any]], where: str = "",
            limits: ModelLimits | None = None) -> Prepared:
    """Check each query against ``model`` and stack them; ``where`` prefixes locations.

    With ``limits``, a query whose ``n_starts`` would make its worst-case work exceed
    ``max_work``, or a batch whose total would exceed ``max_batch_work``, is refused.
    """
    D, d = model.psom.D, model.psom.d
    B = len(queries)
    X = np.full((B, D), np.nan)
    C = np.zeros((B, D))
    S0 = np.full((B, d), np.nan)
    n_starts = np.zeros(B, dtype=int)
    for i, query in enumerate(queries):
        at = f"{where}[{i}]." if where else ""
        if "given" in query:
            _named(model, query, X[i], C[i], at)
        else:
            _positional(model, query, X[i], C[i], at)
        if "s0" in query:
            s0 = query["s0"]
            if len(s0) != d:
                raise InvalidQueryError(f"s0 must have {d} numbers (the intrinsic dimension of "
                                        f"{model.name}), got {len(s0)}", where=f"{at}s0")
            S0[i] = s0
        n_starts[i] = query.get("n_starts", 0)
    if limits is not None:
        _check_work(model, n_starts, limits, where)
    return Prepared(X, C, S0, n_starts)


def _check_work(model: ServedModel, n_starts: np.ndarray, limits: ModelLimits,
                where: str) -> None:
    per_start = model.work_per_start
    most = int(limits.max_work // per_start)
    if n_starts.size == 1:  # one query: the same checks on scalars (a third of the cost)
        i, k = 0, int(n_starts[0]) or model.psom.n_starts
        too_many, total = k > most, float(per_start * k)
    else:
        starts = np.where(n_starts > 0, n_starts, model.psom.n_starts)
        over = np.flatnonzero(starts > most)
        too_many, total = bool(over.size), float(per_start * starts.sum())
        if too_many:
            i, k = int(over[0]), int(starts[over[0]])
    if too_many:
        at = f"{where}[{i}]." if where else ""
        raise InvalidQueryError(f"n_starts={k} could take too long on "
                                f"{model.name}: at most {max(most, 1)} starts",
                                where=f"{at}n_starts")
    if total > limits.max_batch_work:
        raise InvalidQueryError(f"this batch could take {total:.3g} work units, over the limit "
                                f"of {limits.max_batch_work:.3g}: split it or ask fewer starts",
                                where=where or None)


def _positional(model: ServedModel, query: dict, x: np.ndarray, c: np.ndarray, at: str) -> None:
    D = model.psom.D
    values = query["x"]
    if len(values) != D:
        raise InvalidQueryError(f"x must have {D} components for {model.name} "
                                f"({', '.join(model.dims)}), got {len(values)}", where=f"{at}x")
    x[:] = [np.nan if v is None else v for v in values]
    if "c" not in query:  # weight 1 where given: no weighted null; all null is all zero
        c[:] = ~np.isnan(x)
        if not c.any():
            raise InvalidQueryError("all weights are zero: give at least one value with a "
                                    "weight > 0", where=f"{at}x")
        return
    weights = query["c"]
    if len(weights) != D:
        raise InvalidQueryError(f"c must have {D} weights, got {len(weights)}", where=f"{at}c")
    c[:] = weights
    missing = np.flatnonzero(np.isnan(x) & (c > 0))
    if missing.size:
        j = int(missing[0])
        raise InvalidQueryError(f"x[{j}] ({model.dims[j]}) is null but its weight is {c[j]:g} > 0;"
                                " give a value or set its weight to 0", where=f"{at}x[{j}]")
    if not (c > 0).any():
        raise InvalidQueryError("all weights are zero: give at least one value with a weight > 0",
                                where=f"{at}c")


def _named(model: ServedModel, query: dict, x: np.ndarray, c: np.ndarray, at: str) -> None:
    given, weights = query["given"], query.get("weights", {})
    for what, mapping in (("given", given), ("weights", weights)):
        for name in mapping:
            if name not in model.index:
                raise InvalidQueryError(f"{model.name} has no dimension {name!r}; its dimensions "
                                        f"are {', '.join(model.dims)}", where=f"{at}{what}.{name}")
    for name, value in given.items():
        x[model.index[name]] = value
        c[model.index[name]] = 1.0
    for name, weight in weights.items():
        if weight > 0 and name not in given:
            raise InvalidQueryError(f"{name!r} has weight {weight:g} > 0 but no value in 'given'",
                                    where=f"{at}weights.{name}")
        c[model.index[name]] = weight
    if not (c > 0).any():
        raise InvalidQueryError("all weights are zero: give at least one value with a weight > 0",
                                where=f"{at}given")


def complete(model: ServedModel, prepared: Prepared, where: str = "") -> BatchCompletion:
    """Run the prepared queries on the model: one vectorised call per distinct ``n_starts``.

    Rows without ``s0`` start from their best discrete node, which is what the PSOM
    does by default, so that rows with and without a start go in the same call.

    Raises
    ------
    InvalidQueryError
        A completion is not finite: a finite value so far outside the model's range
        (e.g. 1e170) that the search overflows. It is the query's fault (422), not a
        reply that breaks its schema (which the base answers as a 500).
    """
    with np.errstate(over="ignore", invalid="ignore"):
        result = _complete(model, prepared)
    if not (np.isfinite(result.residual).all() and np.isfinite(result.x).all()
            and np.isfinite(result.s).all()):
        finite = (np.isfinite(result.x).all(axis=1) & np.isfinite(result.s).all(axis=1)
                  & np.isfinite(result.residual))
        i = int(np.flatnonzero(~finite)[0])
        raise InvalidQueryError(
            f"the completion overflowed (not finite): a value is far outside the range of "
            f"{model.name}; send values of the model's order of magnitude",
            where=f"{where}[{i}]" if where else None)
    return result


def _complete(model: ServedModel, prepared: Prepared) -> BatchCompletion:
    psom = model.psom
    X, C, S0 = prepared.X, prepared.C, prepared.S0.copy()
    unset = np.isnan(S0).any(axis=1)
    if unset.all():
        S0 = None
    elif unset.any():
        S0[unset] = psom.node_positions(psom.best_nodes(X[unset], C[unset], 1))[:, 0, :]
    first = int(prepared.n_starts[0])
    if X.shape[0] == 1 or (prepared.n_starts == first).all():  # one call (np.unique costs
        return psom.complete_batch(X, C, S0, n_starts=first or None)  # more for one query)
    groups = np.unique(prepared.n_starts)
    B = X.shape[0]
    out = {f: None for f in ("x", "s", "residual", "iterations", "converged", "underdetermined")}
    for k in groups:
        rows = np.flatnonzero(prepared.n_starts == k)
        part = psom.complete_batch(X[rows], C[rows], None if S0 is None else S0[rows],
                                   n_starts=int(k) or None)
        for f in out:
            value = getattr(part, f)
            if out[f] is None:
                out[f] = np.empty((B, *value.shape[1:]), dtype=value.dtype)
            out[f][rows] = value
    return BatchCompletion(**out)


def replies(model: ServedModel, result: BatchCompletion) -> list[dict[str, Any]]:
    """One ``completion-reply`` per row of ``result``."""
    dims = model.dims
    xs, ss = result.x.tolist(), result.s.tolist()
    residual, iterations = result.residual.tolist(), result.iterations.tolist()
    converged, under = result.converged.tolist(), result.underdetermined.tolist()
    return [{"x": x, "values": dict(zip(dims, x, strict=True)), "s": s,
             "residual": max(r, 0.0), "iterations": int(n), "converged": bool(ok),
             "underdetermined": bool(u)}
            for x, s, r, n, ok, u in zip(xs, ss, residual, iterations, converged, under,
                                         strict=True)]
