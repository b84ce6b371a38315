"""Checks on the arrays and hyperparameters that enter an LLM network.

Each check raises an error of :mod:`sensorimotor.llm.errors` that says what to fix.
"""

from __future__ import annotations

import math
import numbers

import numpy as np

from sensorimotor import checks
from sensorimotor.checks import MAX_ABS, is_integer, is_real
from sensorimotor.llm.errors import (
    EmptyDataError,
    InputScaleError,
    InvalidLabelError,
    InvalidParameterError,
    NonFiniteInputError,
    NonNumericInputError,
    ShapeMismatchError,
)

LABEL_KINDS = "biufUS"
"""numpy dtype kinds accepted as class labels (bool, ints, floats, strings)."""


def _as_float_array(a, name: str) -> np.ndarray:
    try:
        arr = np.asarray(a)
    except ValueError as exc:  # numpy refuses ragged nested sequences
        raise ShapeMismatchError(
            f"{name} is ragged (rows of unequal length); pass a rectangular array."
        ) from exc
    if arr.dtype.kind == "O":
        try:
            arr = arr.astype(np.float64)
        except (TypeError, ValueError) as exc:
            raise NonNumericInputError(
                f"{name} holds non-numeric objects; pass an array of real numbers."
            ) from exc
    if arr.dtype.kind not in "biuf":
        raise NonNumericInputError(
            f"{name} has dtype {arr.dtype}; pass real numbers (convert strings with float)."
        )
    return arr.astype(np.float64, copy=False)


def check_scale(arr: np.ndarray, name: str) -> np.ndarray:
    """Raise :class:`InputScaleError` if ``arr`` holds a value beyond +-``MAX_ABS``."""
    if arr.size and float(np.max(np.abs(arr))) > MAX_ABS:
        raise InputScaleError(
            f"{name} holds values of magnitude {float(np.max(np.abs(arr))):.3g} > {MAX_ABS:g}, "
            "where distances overflow; rescale the data (e.g. to unit size)."
        )
    return arr


def as_matrix(a, name: str, n_cols: int | None = None, column: bool = False) -> np.ndarray:
    """Return ``a`` as a finite float64 array of shape (n, n_cols), n >= 1.

    A 1-D array is read as n samples of one feature only when ``n_cols == 1`` or
    ``column`` is set; otherwise it is rejected, because guessing the orientation hides
    bugs.  Strings, ragged rows, NaN/inf and values beyond +-``MAX_ABS`` are refused.
    """
    arr = _as_float_array(a, name)
    if arr.ndim == 1 and (n_cols == 1 or column):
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
    return check_scale(arr, name)


def same_rows(X: np.ndarray, Y: np.ndarray, names: tuple[str, str] = ("X", "Y")) -> None:
    """Raise :class:`ShapeMismatchError` unless ``X`` and ``Y`` have the same number of rows."""
    if X.shape[0] != Y.shape[0]:
        raise ShapeMismatchError(
            f"{names[0]} has {X.shape[0]} rows but {names[1]} has {Y.shape[0]}; "
            "they must pair sample by sample."
        )


def _typed_labels(labels: np.ndarray, name: str) -> np.ndarray:
    """An object array of labels as a typed array (all strings or all real numbers)."""
    values = labels.tolist()
    if all(isinstance(v, str) for v in values):
        return labels.astype(str)
    if all(isinstance(v, numbers.Real) for v in values):
        return np.asarray(values)
    kinds = sorted({type(v).__name__ for v in values})
    raise InvalidLabelError(
        f"{name} of types {kinds} cannot be sorted; use all numbers or all strings."
    )


def as_labels(labels, name: str = "labels", n_rows: int | None = None) -> np.ndarray:
    """Return ``labels`` as a 1-D array of sortable labels (numbers or strings, no NaN).

    The labels keep their dtype: floats stay floats, ints ints, strings strings.
    """
    # a list keeps its elements' types (numpy would turn [1, "a"] into the strings "1", "a")
    as_objects = isinstance(labels, list | tuple)
    try:
        arr = np.asarray(labels, dtype=object if as_objects else None)
    except ValueError as exc:
        raise ShapeMismatchError(f"{name} is ragged; pass a 1-D sequence of labels.") from exc
    if arr.ndim != 1:
        raise ShapeMismatchError(f"{name} must be 1-D (n,), got shape {arr.shape}")
    if n_rows is not None and arr.shape[0] != n_rows:
        raise ShapeMismatchError(
            f"X has {n_rows} rows but {name} has {arr.shape[0]}; they must pair sample by sample."
        )
    if arr.dtype.kind == "O":
        arr = _typed_labels(arr, name)
    if arr.dtype.kind not in LABEL_KINDS:
        raise InvalidLabelError(f"{name} have dtype {arr.dtype}; use numbers or strings.")
    if arr.dtype.kind == "f" and np.any(np.isnan(arr)):
        raise NonFiniteInputError(f"{name} hold NaN; drop or relabel those samples.")
    return arr


# ---------------------------------------------------------------- hyperparameters
def check_int(name: str, value, minimum: int) -> int:
    """``value`` as an int >= ``minimum``; bools, floats and strings are refused."""
    if not is_integer(value):
        raise InvalidParameterError(f"{name} must be an int >= {minimum}, got {value!r}")
    if value < minimum:
        raise InvalidParameterError(f"{name} must be >= {minimum}, got {value}")
    return int(value)


def check_real(name: str, value, minimum: float = -math.inf, allow_inf: bool = False) -> float:
    """``value`` as a float >= ``minimum`` (NaN refused; inf only if ``allow_inf``)."""
    if not is_real(value):
        raise InvalidParameterError(f"{name} must be a real number, got {value!r}")
    value = float(value)
    if math.isnan(value) or (math.isinf(value) and not allow_inf) or not (value >= minimum):
        bound = "" if minimum == -math.inf else f" >= {minimum}"
        kind = "number" if allow_inf else "finite number"
        raise InvalidParameterError(f"{name} must be a {kind}{bound}, got {value}")
    return value


def as_generator(random_state, name: str = "random_state") -> np.random.Generator:
    """A numpy Generator from None, a non-negative int seed or a Generator (returned as is)."""
    return checks.as_generator(random_state, InvalidParameterError, name)
