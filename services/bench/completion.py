"""``sensorimotor bench completion``: PSOM completion speed beside scipy's Levenberg-Marquardt.

Two models on the same random queries: the paper's 6-D PUMA PSOM (3^6 = 729 nodes,
15-D; the 9 pose components given, the 6 angles completed) and the 3-D positioning
PSOM (3^3 = 27 nodes, 6-D; x, y, z given). The peer solves each query alone with
``scipy.optimize.least_squares(method="lm")`` on the same residual, the same analytic
Jacobian and the same start (the best discrete node), so the ratio measures the
solver and its batching, not the model.
"""

from __future__ import annotations

import time

import numpy as np
from tqdm import tqdm

from sensorimotor.kinematics import puma
from sensorimotor.psom import PSOM
from sensorimotor_services.common import non_negative_int, positive_int

DESCRIPTION = ("PSOM completion latency and batched throughput beside "
               "scipy.optimize.least_squares(method='lm'), puma6 (729 nodes) and position3 (27)")
BATCH_SIZES = (1, 100, 1000)


def add_arguments(parser) -> None:
    parser.add_argument("--queries", type=positive_int, default=1000, metavar="N",
                        help="random target poses per model (default 1000)")
    parser.add_argument("--scipy-queries", type=positive_int, default=200, metavar="N",
                        help="queries solved by the scipy peer (default 200)")
    parser.add_argument("--seed", type=non_negative_int, default=0, metavar="N",
                        help="random seed (default 0)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def build_models() -> dict[str, tuple[PSOM, int]]:
    """The two benchmark models and, for each, how many leading (angle) dimensions are asked."""
    from sensorimotor.models import builtin  # imported here: the CLI lists benchmarks at start

    return {"puma6": (builtin.puma_ik(n=3), 6), "position3": (builtin.puma_position(n=3), 3)}


def make_queries(psom: PSOM, n_angles: int, n: int, rng: np.random.Generator) -> np.ndarray:
    """Queries (n, D): the manifold's own pose components at random joint angles, angles missing."""
    q = puma.sample_joints(n, rng, n_joints=n_angles)
    X = puma.embed(q) if n_angles == 6 else puma.embed_position(q)
    X[:, :n_angles] = np.nan
    return X


def time_single(psom: PSOM, X: np.ndarray, progress: bool) -> np.ndarray:
    """Seconds per query, one ``complete`` call each."""
    for x in X[:20]:  # warm-up
        psom.complete(x)
    times = np.empty(len(X))
    for i, x in enumerate(tqdm(X, desc="single", disable=not progress, leave=False)):
        t0 = time.perf_counter()
        psom.complete(x)
        times[i] = time.perf_counter() - t0
    return times


def batch_throughput(psom: PSOM, X: np.ndarray, batch: int, min_seconds: float = 0.5,
                     n_threads: int | None = None) -> float:
    """Completions per second in batches of ``batch`` rows of X, repeated for ``min_seconds``.

    ``n_threads``: as :meth:`PSOM.complete_batch` (default: every CPU for big batches).
    """
    batch = min(batch, len(X))
    done, elapsed, start = 0, 0.0, 0
    while elapsed < min_seconds:
        rows = X[start:start + batch]
        if len(rows) < batch:  # wrap around
            start, rows = 0, X[:batch]
        t0 = time.perf_counter()
        psom.complete_batch(rows, n_threads=n_threads)
        elapsed += time.perf_counter() - t0
        done += batch
        start += batch
    return done / elapsed


def scipy_peer(psom: PSOM, X: np.ndarray, progress: bool) -> tuple[float, np.ndarray]:
    """Mean seconds per query and the residuals of scipy's LM on the same problems."""
    from scipy.optimize import least_squares  # 0.6 s to import: only when the bench runs

    C = np.where(np.isnan(X), 0.0, 1.0)
    starts = psom.node_positions(psom.best_nodes(X, C, 1)[:, 0])
    residuals = np.empty(len(X))
    t0 = time.perf_counter()
    for i in tqdm(range(len(X)), desc="scipy", disable=not progress, leave=False):
        c, x = np.sqrt(C[i]), np.nan_to_num(X[i])
        result = least_squares(lambda s, c=c, x=x: c * (x - psom.value(s)), starts[i],
                               jac=lambda s, c=c: -c[:, None] * psom.jacobian(s), method="lm")
        residuals[i] = 2 * result.cost
    return (time.perf_counter() - t0) / len(X), residuals


def run(args) -> dict:
    rng = np.random.default_rng(args.seed)
    progress = not args.no_progress
    report = {"benchmark": "completion", "queries": args.queries, "models": {}}
    for name, (psom, n_angles) in build_models().items():
        X = make_queries(psom, n_angles, args.queries, rng)
        single = time_single(psom, X[: min(len(X), 500)], progress)
        qps = {str(b): round(batch_throughput(psom, X, b), 1) for b in BATCH_SIZES}
        one_thread = batch_throughput(psom, X, 1000, n_threads=1)
        scipy_s, scipy_res = scipy_peer(psom, X[: args.scipy_queries], progress)
        ours = psom.complete_batch(X[: args.scipy_queries])
        per_query_ms = 1000.0 / qps["1000"]
        report["models"][name] = {
            "nodes": int(np.prod(psom.grid_shape)), "dims": psom.D,
            "single_p50_ms": round(float(np.median(single)) * 1e3, 4),
            "single_p99_ms": round(float(np.percentile(single, 99)) * 1e3, 4),
            "batch_qps": qps,
            "scipy_single_ms": round(scipy_s * 1e3, 4),
            "speedup_vs_scipy": round(scipy_s * 1e3 / per_query_ms, 1),
            # scipy runs on one thread: the same ratio with our batch on one thread too
            "batch_1000_qps_one_thread": round(one_thread, 1),
            "speedup_vs_scipy_one_thread": round(scipy_s * one_thread, 1),
            "residual_median": float(np.median(ours.residual)),
            "scipy_residual_median": float(np.median(scipy_res)),
            "converged_fraction": float(ours.converged.mean()),
        }
    return report
