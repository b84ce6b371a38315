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

from sensorimotor.experiments.goals import goal_lines
from sensorimotor.experiments.regression_peers import METHOD_LABELS, PeerPrediction, fit_predict
from sensorimotor.psom import PSOM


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


SELECTED_SPACING = "inset"
"""The node spacing the PUMA goals are judged on: chosen on validation targets (seed 123, see
:mod:`sensorimotor.models.builtin`), not on the test targets. Taking the best of the three
spacings on the test targets would pick the luckiest one and judge it on the data it was
picked on."""


def selected_row(rows: Sequence[dict], spacing: str = SELECTED_SPACING) -> dict:
    """The row of ``spacing`` (chosen on validation targets), else the first row (the
    caller's own choice when it ran without that spacing); never the best on the test set."""
    return next((r for r in rows if r["spacing"] == spacing), rows[0])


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


def search_rows(psom: PSOM, complete: Callable,
                errors: Callable[[np.ndarray, np.ndarray], np.ndarray],
                q_true: np.ndarray, targets: np.ndarray, n_starts: int,
                floor: float) -> tuple[np.ndarray, dict]:
    """Complete ``targets`` with our search and with the naive one; count gross failures.

    Ours: ``n_starts`` starts in ``psom``'s box. Naive ("before"): the same prototypes with
    the default box (node hull + 10 %) and one start. Each is also started at the true
    angles for the attainable error and residual (:func:`gross_failures`).

    Parameters
    ----------
    psom : the fitted PSOM.
    complete : ``complete(psom, targets, n_starts, S0=None) -> (q (B, m), residuals (B,))``.
    errors : ``errors(q (B, m), targets) -> (B,)`` errors in metres.
    q_true : array, shape (B, m)
        The joint angles the targets were made from.
    targets : array, shape (B, k)
    n_starts, floor : our starts; the gross-failure floor (m).

    Returns
    -------
    q : array, shape (B, m)
        Our completed angles.
    row : dict
        ``gross_failures_before``, ``max_mm_before``, ``gross_failures``,
        ``seconds_per_query`` (of our search).
    """
    naive = PSOM(psom.nodes).fit(psom.prototypes_, dims=psom.dims_)  # default box, one start
    (q, res), seconds = timed(complete, psom, targets, n_starts)
    err = errors(q, targets)
    q_at, res_at = complete(psom, targets, 1, S0=q_true)
    q_nv, res_nv = complete(naive, targets, 1)
    q_nv_at, res_nv_at = complete(naive, targets, 1, S0=q_true)
    err_naive = errors(q_nv, targets)
    return q, {
        "gross_failures_before": gross_failures(err_naive, res_nv, errors(q_nv_at, targets),
                                                res_nv_at, floor),
        "max_mm_before": float(err_naive.max() * 1e3),
        "gross_failures": gross_failures(err, res, errors(q_at, targets), res_at, floor),
        "seconds_per_query": seconds / len(targets),
    }


def pybullet_variants() -> tuple[tuple[str, object], ...]:
    """``(method, IKSettings)`` of the pybullet peer: tuned (:class:`IKSettings`' defaults)
    and pybullet's default call."""
    from sensorimotor.kinematics.bullet import IKSettings  # pybullet only where it is used

    return (("pybullet-ik", IKSettings()),
            ("pybullet-ik-default", IKSettings.pybullet_defaults()))


def ik_params(settings) -> dict:
    """The ``calculateInverseKinematics`` arguments of an ``IKSettings``, for a peer row."""
    return {"jointDamping": settings.joint_damping,
            "maxNumIterations": settings.max_iterations,
            "residualThreshold": settings.residual_threshold}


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


def format_report(result: dict, title: str, paper: Callable[[dict], str],
                  columns: Sequence[tuple[str, str, str]],
                  peer_columns: Sequence[tuple[str, str, str]]) -> str:
    """A robot experiment's table: ``title``, its ``results`` rows with a ``paper`` cell
    from ``paper(row)``, its ``peers`` rows, one line per goal (``goal``, ``met``,
    ``measured``)."""
    rows = [{**r, "paper": paper(r)} for r in result["results"]]
    lines = [title, format_rows(rows, columns), "", format_rows(result["peers"], peer_columns),
             ""]
    lines += goal_lines(result["goals"])
    return "\n".join(lines)
