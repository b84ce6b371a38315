"""Checks on the arrays that enter an LLM network; each raises an error that says what to fix."""

from __future__ import annotations

import numpy as np

from sensorimotor.llm.errors import EmptyDataError, NonFiniteInputError, ShapeMismatchError


def as_matrix(a, name: str, n_cols: int | None = None) -> np.ndarray:
    """Return ``a`` as a finite float64 array of shape (n, n_cols), n >= 1.

    A 1-D array is read as n samples of one feature only when ``n_cols == 1``;
    otherwise it is rejected, because guessing the orientation hides bugs.
    """
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim == 1 and n_cols == 1:
        arr = arr[:, None]
    if arr.ndim != 2:
        raise ShapeMismatchError(
            f"{name} must be 2-D (n_samples, n_features); got shape {arr.shape}. "
            "Reshape a single sample with x[None, :]."
        )
    if arr.shape[0] == 0:
        raise EmptyDataError(f"{name} has no rows (shape {arr.shape}); pass at least one sample.")
    if arr.shape[1] == 0:
        raise ShapeMismatchError(f"{name} has no columns (shape {arr.shape}).")
    if n_cols is not None and arr.shape[1] != n_cols:
        raise ShapeMismatchError(
            f"{name} has {arr.shape[1]} columns but the network expects {n_cols}."
        )
    if not np.all(np.isfinite(arr)):
        bad = int(np.count_nonzero(~np.isfinite(arr)))
        raise NonFiniteInputError(f"{name} holds {bad} NaN or infinite values; clean them first.")
    return arr


def same_rows(X: np.ndarray, Y: np.ndarray, names: tuple[str, str] = ("X", "Y")) -> None:
    """Raise :class:`ShapeMismatchError` unless ``X`` and ``Y`` have the same number of rows."""
    if X.shape[0] != Y.shape[0]:
        raise ShapeMismatchError(
            f"{names[0]} has {X.shape[0]} rows but {names[1]} has {Y.shape[0]}; "
            "they must pair sample by sample."
        )
