"""Validation of completion queries: vectors with missing components, weights and starts."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from sensorimotor.psom.errors import QueryError


def _as_float_array(values, what: str) -> np.ndarray:
    """Numbers (``None`` = missing = NaN) as a float array; refuse booleans and strings."""
    if isinstance(values, np.ndarray) and values.dtype.kind in "fiu":
        return values.astype(float)
    arr = np.asarray(values, dtype=object)
    if arr.dtype == object:
        flat = arr.ravel()
        for v in flat:
            if v is not None and (isinstance(v, bool | np.bool_) or not isinstance(
                    v, int | float | np.integer | np.floating)):
                raise QueryError(f"{what} must hold numbers or null, got {v!r}")
        arr = np.array([np.nan if v is None else float(v) for v in flat]).reshape(arr.shape)
    return arr.astype(float)


def prepare_queries(X, C, S0, D: int, d: int, dims: Sequence[str] | None):
    """Check a batch of queries and fill in default weights.

    Parameters
    ----------
    X : array-like, shape (B, D)
        Query vectors; NaN or ``None`` marks a missing component.
    C : array-like, shape (B, D) or (D,), or None
        Weights ``c_i >= 0``; default 1 where a value is given, 0 where it is missing.
    S0 : array-like, shape (B, d), or None
        Optional starting points of the best-match search.

    Returns
    -------
    X, C : arrays, shape (B, D)
    S0 : array, shape (B, d), or None

    Raises
    ------
    QueryError
        Wrong shapes; NaN/inf where the weight is > 0; negative or non-finite weights;
        all weights zero. Messages name the query (row) and the dimension.
    """
    X = _as_float_array(X, "x")
    if X.ndim != 2 or X.shape[1] != D:
        raise QueryError(f"a query vector must have {D} components, got shape {X.shape[1:]}")
    B = X.shape[0]
    if C is None:
        C = (~np.isnan(X)).astype(float)
    else:
        C = _as_float_array(C, "c")
        if C.ndim == 1:
            C = np.broadcast_to(C, (B, C.size))
        if C.shape != X.shape:
            raise QueryError(f"weights must have {D} components, got shape {C.shape[1:]}")
    bad = ~np.isfinite(C) | (C < 0)
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise QueryError(f"query {row}: weight c[{col}]{_name(dims, col)} must be a finite "
                         f"number >= 0, got {C[row, col]}")
    weighted_bad = (C > 0) & ~np.isfinite(X)
    if weighted_bad.any():
        row, col = np.argwhere(weighted_bad)[0]
        kind = "missing" if np.isnan(X[row, col]) else f"not finite ({X[row, col]})"
        raise QueryError(f"query {row}: x[{col}]{_name(dims, col)} is {kind} but its weight is "
                         f"{C[row, col]} > 0; give a value or set the weight to 0")
    all_zero = ~(C > 0).any(axis=1)
    if all_zero.any():
        raise QueryError(f"query {int(np.argmax(all_zero))}: all weights are zero; "
                         "give at least one value with a positive weight")
    if S0 is not None:
        S0 = _as_float_array(S0, "s0")
        if S0.ndim == 1:
            S0 = np.broadcast_to(S0, (B, S0.size))
        if S0.shape != (B, d):
            raise QueryError(f"a start point s0 must have {d} components, got {S0.shape[1:]}")
        if not np.all(np.isfinite(S0)):
            raise QueryError("a start point s0 must be finite")
    return X, np.ascontiguousarray(C), S0


def _name(dims: Sequence[str] | None, col: int) -> str:
    return f" ({dims[col]})" if dims else ""


def named_query(given: Mapping[str, float] | None, weights: Mapping[str, float] | None,
                dims: Sequence[str] | None) -> tuple[np.ndarray, np.ndarray]:
    """Turn ``{"x": 0.4, ...}`` targets and ``{"joint_variance": 0.01}`` weights into (x, c).

    Given dimensions weigh 1 unless ``weights`` says otherwise; a dimension may carry
    a target and a weight. Returns x (D,) with NaN where nothing is given, and c (D,).
    """
    if not dims:
        raise QueryError("this model has no dimension names; use the positional form")
    index = {name: i for i, name in enumerate(dims)}
    x = np.full(len(dims), np.nan)
    c = np.zeros(len(dims))
    for mapping, what in ((given or {}, "given"), (weights or {}, "weights")):
        unknown = sorted(set(mapping) - set(index))
        if unknown:
            raise QueryError(f"unknown dimension name(s) in {what}: {unknown}; "
                             f"this model has {list(dims)}")
    for name, value in (given or {}).items():
        x[index[name]] = _as_float_array([value], f"given[{name!r}]")[0]
        c[index[name]] = 1.0
    for name, value in (weights or {}).items():
        c[index[name]] = _as_float_array([value], f"weights[{name!r}]")[0]
    return x, c


def as_locations(s, d: int) -> tuple[np.ndarray, bool]:
    """Manifold coordinates ``s`` as an array (B, d) and whether one location was given.

    ``s`` is (d,) or (B, d) (a plain number when d = 1). Raises :class:`QueryError` for
    another length, a non-number or a value that is not finite.
    """
    arr = _as_float_array(s, "s")
    if arr.ndim == 0 and d == 1:
        arr = arr.reshape(1)
    if arr.ndim not in (1, 2) or arr.shape[-1] != d:
        raise QueryError(f"s must be {d} grid coordinates, shape ({d},) or (B, {d}); got "
                         f"shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise QueryError("s must be finite")
    return np.atleast_2d(arr), arr.ndim == 1
