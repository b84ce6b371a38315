"""Error measures, gross-failure counts, peer rows and tables shared by the robot experiments.

All errors are measured on the arm: the completed (or predicted) joint angles go through the
forward kinematics and the resulting position is compared with the target. NRMS is the RMS of
the Euclidean error divided by the RMS distance of the targets from their mean.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import numpy as np
from tqdm import tqdm

from sensorimotor.experiments.regression_peers import METHOD_LABELS, PeerPrediction, fit_predict


def nrms(errors: np.ndarray, targets: np.ndarray) -> float:
    """RMS of ``errors`` (B,) over the RMS distance of ``targets`` (B, k) from their mean."""
    spread = np.sqrt(((targets - targets.mean(axis=0)) ** 2).sum(axis=1).mean())
    return float(np.sqrt(np.mean(errors**2)) / spread)


def position_stats(errors: np.ndarray, targets: np.ndarray, scale: float = 1e3,
                   unit: str = "mm") -> dict:
    """``mean_<unit>, rms_<unit>, max_<unit>, nrms`` of Euclidean errors (B,) in metres."""
    e = np.asarray(errors, dtype=float)
    return {
        f"mean_{unit}": float(e.mean() * scale),
        f"rms_{unit}": float(np.sqrt(np.mean(e**2)) * scale),
        f"max_{unit}": float(e.max() * scale),
        "nrms": nrms(e, targets),
    }


def gross_failures(errors: np.ndarray, residuals: np.ndarray, attainable: np.ndarray,
                   attainable_residuals: np.ndarray, floor: float) -> int:
    """Count completions where the search failed far from what this PSOM can do.

    A gross failure (wrong branch, local minimum, a start outside the basin) has an error above
    both ``2 * attainable`` (the error of the same PSOM started at the true joint angles) and
    ``floor`` (1 mm for the PUMA), and a residual above the attainable residual: the search
    ended in a worse minimum of eq. (10) than the one next to the truth. (A lower residual with
    a larger error is the PSOM's own best answer, an interpolation error, not a failure.)
    """
    worse = residuals > attainable_residuals * (1 + 1e-6) + 1e-15
    return int(np.sum((errors > 2.0 * attainable) & (errors > floor) & worse))


def timed(fn: Callable, *args, **kwargs):
    """``(fn(*args, **kwargs), seconds)``."""
    t0 = time.perf_counter()
    out = fn(*args, **kwargs)
    return out, time.perf_counter() - t0


def run_peers(X_train: np.ndarray, Y_train: np.ndarray, X_test: np.ndarray,
              evaluate: Callable[[np.ndarray], dict], methods: Sequence[str], seed: int,
              extra: dict | None = None, progress: bool = True) -> list[dict]:
    """Train each learned peer on the PSOM's samples and score its predictions.

    Parameters
    ----------
    X_train, Y_train : arrays, shape (n, k) and (n, m)
        The PSOM's samples in the experiment's mapping direction (targets -> joint angles).
    X_test : array, shape (B, k)
    evaluate : callable
        Predicted joint angles (B, m) -> dict of error keys (the experiment's row keys).
    methods : names from :data:`regression_peers.PEER_METHODS`
    extra : dict, optional
        Keys copied into every row (e.g. the sample set's nodes and spacing).

    Returns
    -------
    list of dict
        One row per peer: ``method``, ``train_samples``, the error keys, timings, ``params``.
    """
    rows = []
    for method in tqdm(methods, desc="peers", disable=not progress, leave=False):
        pred: PeerPrediction = fit_predict(method, X_train, Y_train, X_test, seed)
        rows.append({
            "method": method, "label": METHOD_LABELS[method],
            "train_samples": pred.train_samples, **(extra or {}),
            **evaluate(pred.Y_pred),
            "fit_seconds": pred.fit_seconds,
            "seconds_per_query": pred.predict_seconds_per_query,
            "params": pred.params,
        })
    return rows


def format_rows(rows: Sequence[dict], columns: Sequence[tuple[str, str, str]]) -> str:
    """A plain-text table: ``columns`` are ``(key, header, format)``, e.g. ``("nrms", "NRMS",
    ".4f")``; missing keys print as ``-``."""
    def cell(row, key, fmt):
        value = row.get(key)
        if value is None:
            return "-"
        if isinstance(value, float) and not np.isfinite(value):
            return "-"
        return format(value, fmt)

    table = [[h for _, h, _ in columns]]
    table += [[cell(r, k, f) for k, _, f in columns] for r in rows]
    widths = [max(len(row[i]) for row in table) for i in range(len(columns))]
    lines = ["  ".join(c.rjust(w) if j else c.ljust(w) for j, (c, w) in
                       enumerate(zip(row, widths, strict=True))) for row in table]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)
