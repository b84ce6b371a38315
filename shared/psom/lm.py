"""Batched, box-bounded Levenberg-Marquardt for the PSOM best-match search (paper eq. 10).

Why our own and not ``scipy.optimize.least_squares``: scipy solves one problem per
call, with Python overhead per iteration and per call; the PSOM answers thousands of
small (d <= ~6) problems at once, so here every query advances one iteration per
step of the loop and all linear algebra is batched. The damping follows Nielsen's
rule (gain-ratio controlled, H. B. Nielsen 1999, as in Madsen, Nielsen & Tingleff,
"Methods for non-linear least squares problems"), which needs no delicate step-size
tuning. Bounds are handled by projection with an active set: a variable at a bound
whose descent direction points outward is frozen for that step.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

Evaluate = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
"""``evaluate(s (B, d)) -> (w (B, D), Jt (B, d, D))``: manifold point and transposed Jacobian."""


@dataclass(frozen=True)
class LMOptions:
    """Stopping and damping parameters of :func:`levenberg_marquardt`."""

    max_iter: int = 100
    xtol: float = 1e-8  # relative step size below which a query has converged
    ftol: float = 1e-10  # relative cost decrease below which a query has converged
    gtol: float = 1e-14  # absolute size of the projected gradient that counts as zero
    tau: float = 1e-3  # initial damping relative to the largest diagonal entry
    mu_max: float = 1e14  # damping (relative) above which no descent is possible any more


@dataclass
class LMResult:
    """Outcome per query: arrays of length B (``s`` and ``w`` have a second axis)."""

    s: np.ndarray  # (B, d)
    w: np.ndarray  # (B, D)
    cost: np.ndarray  # (B,) weighted squared distance sum_i c_i (x_i - w_i)^2
    iterations: np.ndarray  # (B,)
    converged: np.ndarray  # (B,) bool


def _normal_equations(Jt: np.ndarray, C: np.ndarray, r: np.ndarray):
    """``A = J^T C J`` (B, d, d) and the descent direction ``g = J^T C r`` (B, d)."""
    JtC = Jt * C[:, None, :]
    A = JtC @ Jt.transpose(0, 2, 1)
    g = (JtC @ r[:, :, None])[:, :, 0]
    return A, g


def levenberg_marquardt(
    evaluate: Evaluate,
    X: np.ndarray,
    C: np.ndarray,
    S0: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    options: LMOptions = LMOptions(),
) -> LMResult:
    """Minimise ``sum_i C[b, i] (X[b, i] - w_i(s_b))^2`` over ``s_b`` in a box, for every b.

    Parameters
    ----------
    evaluate : callable
        See :data:`Evaluate`.
    X, C : arrays, shape (B, D)
        Targets (finite wherever ``C > 0``; other entries are ignored) and weights.
    S0 : array, shape (B, d)
        Starting points, inside the box.
    lower, upper : arrays, shape (d,)
        The box for ``s`` (``-inf``/``inf`` allowed).
    options : LMOptions

    Returns
    -------
    LMResult
    """
    X = np.where(C > 0, X, 0.0)
    B, d = S0.shape
    out = LMResult(s=np.clip(S0.astype(float), lower, upper), w=np.empty(X.shape),
                   cost=np.empty(B), iterations=np.zeros(B, dtype=int),
                   converged=np.zeros(B, dtype=bool))
    # Working arrays hold only the queries still being solved ("active"); they are
    # compacted when some finish, so an iteration does no per-query gather/scatter.
    ids = np.arange(B)
    s = out.s.copy()
    w, Jt = evaluate(s)
    r = X - w
    cost = np.einsum("bi,bi,bi->b", C, r, r)
    A, g = _normal_equations(Jt, C, r)
    scale = np.maximum(np.einsum("bii->bi", A).max(axis=1), 1e-300)
    mu, nu = options.tau * scale, np.full(B, 2.0)
    floor = 1e-30 * (1.0 + np.einsum("bi,bi,bi->b", C, X, X))  # cost that counts as exact
    finished = cost <= floor
    iters = np.zeros(B, dtype=int)
    eye = np.eye(d)
    for _ in range(options.max_iter + 1):
        if finished.any():
            done_ids = ids[finished]
            out.s[done_ids], out.w[done_ids], out.cost[done_ids] = (
                s[finished], w[finished], cost[finished])
            out.iterations[done_ids], out.converged[done_ids] = iters[finished], True
            keep = ~finished
            ids, s, w, Jt, r, cost, A, g, mu, nu, X, C, scale, floor, iters = (
                a[keep] for a in (ids, s, w, Jt, r, cost, A, g, mu, nu, X, C, scale, floor, iters))
        if ids.size == 0 or iters[0] >= options.max_iter:
            break
        frozen = ((s <= lower) & (g < 0)) | ((s >= upper) & (g > 0))
        free = ~frozen
        gf = np.where(frozen, 0.0, g)
        stationary = np.abs(gf).max(axis=1) <= options.gtol  # projected gradient vanishes
        Af = A * (free[:, :, None] & free[:, None, :]) + frozen[:, :, None] * eye
        delta = np.linalg.solve(Af + mu[:, None, None] * eye, gf[:, :, None])[:, :, 0]
        s_new = np.clip(s + delta, lower, upper)
        step = s_new - s
        w_new, Jt_new = evaluate(s_new)
        r_new = X - w_new
        cost_new = np.einsum("bi,bi,bi->b", C, r_new, r_new)
        r_lin = r - (step[:, None, :] @ Jt)[:, 0, :]
        predicted = cost - np.einsum("bi,bi,bi->b", C, r_lin, r_lin)
        actual = cost - cost_new
        rho = np.where(predicted > 0, actual / np.where(predicted > 0, predicted, 1.0), -1.0)
        accept = (rho > 0) & (actual > 0) & ~stationary
        iters += ~stationary

        # Damping update (Nielsen): shrink smoothly on success, grow geometrically on failure.
        factor = np.maximum(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
        mu = np.where(accept, mu * factor, mu * nu)
        nu = np.where(accept, 2.0, nu * 2.0)

        A_new, g_new = _normal_equations(Jt_new, C, r_new)
        tiny_step = np.abs(step).max(axis=1) <= options.xtol * (np.abs(s_new).max(axis=1)
                                                                 + options.xtol)
        flat = actual <= options.ftol * cost
        a1, a2, a3 = accept[:, None], accept[:, None, None], accept
        s, w, r = np.where(a1, s_new, s), np.where(a1, w_new, w), np.where(a1, r_new, r)
        Jt, A = np.where(a2, Jt_new, Jt), np.where(a2, A_new, A)
        g, cost = np.where(a1, g_new, g), np.where(a3, cost_new, cost)
        # Damping this large means no step decreases the cost: a minimum to machine precision.
        stalled = ~accept & (mu > options.mu_max * scale)
        finished = stationary | stalled | (accept & (tiny_step | flat | (cost <= floor)))
    # Whatever is still active ran out of iterations.
    out.s[ids], out.w[ids], out.cost[ids], out.iterations[ids] = s, w, cost, iters
    return out


def levenberg_marquardt_one(
    evaluate: Evaluate,
    x: np.ndarray,
    c: np.ndarray,
    s0: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    options: LMOptions = LMOptions(),
) -> LMResult:
    """:func:`levenberg_marquardt` for one query (x, c of shape (D,), s0 of shape (d,)).

    The same algorithm, step for step, written with Python control flow instead of masks:
    a single completion is the gateway's hot path, and there numpy's per-call overhead,
    not arithmetic, is the cost (about 25 calls per iteration here against 70 in the
    batched loop; measured 2.3x faster per query). Returns an :class:`LMResult` of B = 1.
    """
    x = np.where(c > 0, x, 0.0)
    s = np.clip(s0.astype(float), lower, upper)
    w, Jt = (a[0] for a in evaluate(s[None]))
    r = x - w
    cost = float(c @ (r * r))
    JtC = Jt * c
    A, g = JtC @ Jt.T, JtC @ r
    floor = 1e-30 * (1.0 + float(c @ (x * x)))
    scale = max(float(A.diagonal().max()), 1e-300)
    mu, nu = options.tau * scale, 2.0
    eye = np.eye(s.size)
    iterations, converged = 0, cost <= floor
    while not converged and iterations < options.max_iter:
        frozen = ((s <= lower) & (g < 0)) | ((s >= upper) & (g > 0))
        gf, Af = g, A
        if frozen.any():
            gf = np.where(frozen, 0.0, g)
            Af = A * np.outer(~frozen, ~frozen) + np.diag(frozen.astype(float))
        if np.abs(gf).max() <= options.gtol:  # projected gradient vanishes
            converged = True
            break
        iterations += 1
        s_new = np.clip(s + np.linalg.solve(Af + mu * eye, gf), lower, upper)
        step = s_new - s
        w_new, Jt_new = (a[0] for a in evaluate(s_new[None]))
        r_new = x - w_new
        cost_new = float(c @ (r_new * r_new))
        r_lin = r - step @ Jt
        predicted = cost - float(c @ (r_lin * r_lin))
        actual = cost - cost_new
        rho = actual / predicted if predicted > 0 else -1.0
        if rho > 0 and actual > 0:
            tiny_step = np.abs(step).max() <= options.xtol * (np.abs(s_new).max() + options.xtol)
            flat = actual <= options.ftol * cost
            s, w, Jt, r, cost = s_new, w_new, Jt_new, r_new, cost_new
            JtC = Jt * c
            A, g = JtC @ Jt.T, JtC @ r
            mu *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
            nu = 2.0
            converged = bool(tiny_step or flat or cost <= floor)
        else:
            mu *= nu
            nu *= 2.0
            converged = mu > options.mu_max * scale  # no step decreases the cost any more
    return LMResult(s=s[None], w=w[None], cost=np.array([cost]),
                    iterations=np.array([iterations]), converged=np.array([converged]))
