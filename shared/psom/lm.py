"""Box-bounded Levenberg-Marquardt for the PSOM best-match search (paper eq. 10), compiled.

Why our own and not ``scipy.optimize.least_squares``: scipy solves one problem per call
with Python in every iteration (its MINPACK loop calls back into Python for the residual
and the Jacobian); the PSOM answers thousands of small (d <= ~6) problems, so here the
whole search of a query, manifold evaluations included, runs compiled (numba) and without
the GIL, and a batch is split over threads. The damping follows Nielsen's rule
(gain-ratio controlled, H. B. Nielsen 1999, as in Madsen, Nielsen & Tingleff, "Methods
for non-linear least squares problems"), which needs no delicate step-size tuning.
Bounds are handled by projection with an active set: a variable at a bound whose descent
direction points outward is frozen for that step.

Only the dimensions with a positive weight enter the search (the caller passes the
prototypes restricted to them), and the full vector is evaluated once at the end.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from sensorimotor.psom.contraction import axis_factors, manifold


@dataclass(frozen=True)
class LMOptions:
    """Stopping and damping parameters of the search."""

    max_iter: int = 100
    xtol: float = 1e-8  # relative step size below which a query has converged
    ftol: float = 1e-10  # relative cost decrease below which a query has converged
    gtol: float = 1e-14  # absolute size of the projected gradient that counts as zero
    tau: float = 1e-3  # initial damping relative to the largest diagonal entry
    mu_max: float = 1e14  # damping (relative) above which no descent is possible any more

    def as_array(self) -> np.ndarray:
        return np.array([self.max_iter, self.xtol, self.ftol, self.gtol, self.tau,
                         self.mu_max])


@njit(cache=True, nogil=True)
def _normal_equations(jt, c, r, A, g):  # pragma: no cover
    """``A = J^T C J`` (d, d) and ``g = J^T C r`` (d,) from ``jt`` (d, D)."""
    d, D = jt.shape
    for i in range(d):
        acc = 0.0
        for m in range(D):
            acc += jt[i, m] * c[m] * r[m]
        g[i] = acc
        for j in range(i + 1):
            acc = 0.0
            for m in range(D):
                acc += jt[i, m] * c[m] * jt[j, m]
            A[i, j] = acc
            A[j, i] = acc


@njit(cache=True, nogil=True)
def _damped_step(A, g, frozen, mu, L, delta):  # pragma: no cover
    """Solve ``(A_f + mu I) delta = g_f`` by Cholesky, frozen variables held at 0.

    Returns False if the matrix is not numerically positive definite (the caller then
    treats the step as failed and raises the damping).
    """
    d = g.size
    for i in range(d):
        for j in range(d):
            if frozen[i] or frozen[j]:
                L[i, j] = (1.0 + mu) if i == j else 0.0
            else:
                L[i, j] = A[i, j] + (mu if i == j else 0.0)
    for j in range(d):  # in-place Cholesky, lower triangle
        acc = L[j, j]
        for k in range(j):
            acc -= L[j, k] * L[j, k]
        if not acc > 0.0:
            return False
        L[j, j] = np.sqrt(acc)
        for i in range(j + 1, d):
            acc = L[i, j]
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            L[i, j] = acc / L[j, j]
    for i in range(d):  # forward: L y = g_f
        acc = 0.0 if frozen[i] else g[i]
        for k in range(i):
            acc -= L[i, k] * delta[k]
        delta[i] = acc / L[i, i]
    for i in range(d - 1, -1, -1):  # backward: L^T delta = y
        acc = delta[i]
        for k in range(i + 1, d):
            acc -= L[k, i] * delta[k]
        delta[i] = acc / L[i, i]
    return True


@njit(cache=True, nogil=True)
def _weighted_sq(c, r):  # pragma: no cover
    acc = 0.0
    for m in range(r.size):
        acc += c[m] * r[m] * r[m]
    return acc


@njit(cache=True, nogil=True)
def _evaluate(x, c, s, coef, dcoef, centre, half_span, shape, Wa, val, der, w, jt, r, A,
              g):  # pragma: no cover
    """At ``s``: the manifold point ``w``, its Jacobian ``jt``, the residual ``r``, the normal
    equations ``A``, ``g``; returns the weighted cost."""
    axis_factors(s, coef, dcoef, centre, half_span, shape, val, der)
    manifold(Wa, shape, val, der, True, w, jt)
    for m in range(x.size):
        r[m] = x[m] - w[m]
    _normal_equations(jt, c, r, A, g)
    return _weighted_sq(c, r)


@njit(cache=True, nogil=True)
def _leave_flat_point(x, c, s, lower, upper, frozen, A, cost, halvings, coef, dcoef, centre,
                      half_span, shape, Wa, val, der, w_new, jt_new, s_new):  # pragma: no cover
    """At a point where the gradient vanishes but a residual is left, probe every free axis
    along which the residual does not change to first order (a start on the flank of a
    parabola, a saddle): ``s +- h`` with ``h`` a tenth of the grid's half span, halved up
    to ``halvings`` times while neither side is lower: for a small target the step
    overshoots (``u^2 = 0.001`` from ``u = 0``: ``h^2 = 0.01`` lands further off than the
    start). Returns True with ``s_new`` the lowest point found if it is lower than ``cost``.

    Gauss-Newton's curvature ``A`` is blind there (0 along that axis), so without this
    the search stopped at once and called a local maximum "converged". At a regular
    minimum no axis is flat and nothing is probed.
    """
    d, Da = s.size, x.size
    best, best_room, best_axis, best_value = cost, 0.0, -1, 0.0
    for i in range(d):
        h = 0.1 * half_span[i]
        if frozen[i] or A[i, i] * h * h > 1e-9 * cost:
            continue
        for _ in range(halvings + 1):
            lower_here = False
            for sign in (-1.0, 1.0):
                s_new[:] = s
                s_new[i] = min(max(s[i] + sign * h, lower[i]), upper[i])
                if s_new[i] == s[i]:
                    continue
                axis_factors(s_new, coef, dcoef, centre, half_span, shape, val, der)
                manifold(Wa, shape, val, der, False, w_new, jt_new)
                probe = 0.0
                for m in range(Da):
                    probe += c[m] * (x[m] - w_new[m]) ** 2
                lower_here = lower_here or probe < cost
                room = upper[i] - s[i] if sign > 0 else s[i] - lower[i]
                tie = abs(probe - best) <= 1e-12 * cost
                # lower wins; of two alike (a symmetric flank), the side with more room
                if (probe < best and not tie) or (tie and best_axis >= 0 and room > best_room):
                    best, best_room, best_axis, best_value = probe, room, i, s_new[i]
            if lower_here:
                break
            h *= 0.5
    s_new[:] = s
    if best_axis < 0:
        return False
    s_new[best_axis] = best_value
    return True


@njit(cache=True, nogil=True)
def _search(x, c, s, lower, upper, opts, coef, dcoef, centre, half_span, shape,
            Wa):  # pragma: no cover
    """One search from ``s`` (d,), updated in place; returns (cost, iterations, converged).

    ``x``, ``c`` (Da,) are the weighted dimensions only and ``Wa`` (N * Da,) the
    prototypes restricted to them.
    """
    # Scratch allocated here, not passed in: arrays LLVM sees allocated in this function
    # cannot alias, so the contraction loops vectorise (passed in: measured 5x slower).
    d, Da, n_max = s.size, x.size, coef.shape[1]
    val, der = np.empty((d, n_max)), np.empty((d, n_max))
    w, jt, w_new, jt_new = np.empty(Da), np.empty((d, Da)), np.empty(Da), np.empty((d, Da))
    r, r_new, A, g = np.empty(Da), np.empty(Da), np.empty((d, d)), np.empty(d)
    L, delta, s_new, frozen = np.empty((d, d)), np.empty(d), np.empty(d), np.zeros(d, np.bool_)
    max_iter, xtol, ftol, gtol, tau, mu_max = (int(opts[0]), opts[1], opts[2], opts[3],
                                               opts[4], opts[5])
    for i in range(d):
        s[i] = min(max(s[i], lower[i]), upper[i])
    cost = _evaluate(x, c, s, coef, dcoef, centre, half_span, shape, Wa, val, der, w, jt, r, A,
                     g)
    floor = 1e-30 * (1.0 + _weighted_sq(c, x))
    # A flat axis's probe is halved (11 times at most, to 1/2048) only for a residual that
    # matters: at an exact answer (1e-24 against 1e-30) the halvings would cost 24 manifold
    # evaluations per underdetermined axis and buy nothing.
    significant = 1e-16 * (1.0 + _weighted_sq(c, x))
    scale = 1e-300
    for i in range(d):
        scale = max(scale, A[i, i])
    mu, nu = tau * scale, 2.0
    iterations, converged = 0, cost <= floor
    stalled = False  # the last step was below xtol / ftol: done, unless on a flat axis
    while not converged and (iterations < max_iter or stalled):
        g_max = 0.0
        for i in range(d):
            frozen[i] = (s[i] <= lower[i] and g[i] < 0) or (s[i] >= upper[i] and g[i] > 0)
            if not frozen[i]:
                g_max = max(g_max, abs(g[i]))
        if g_max <= gtol or stalled:  # a minimum, unless an axis is flat (a saddle)
            stalled = False
            halvings = 11 if cost > significant else 0
            if cost > floor and _leave_flat_point(x, c, s, lower, upper, frozen, A, cost,
                                                  halvings, coef, dcoef, centre, half_span,
                                                  shape, Wa, val, der, w_new, jt_new, s_new):
                iterations += 1
                s[:] = s_new
                cost = _evaluate(x, c, s, coef, dcoef, centre, half_span, shape, Wa, val, der,
                                 w, jt, r, A, g)
                for i in range(d):
                    scale = max(scale, A[i, i])
                mu, nu = tau * scale, 2.0
                continue
            converged = True
            break
        iterations += 1
        ok = _damped_step(A, g, frozen, mu, L, delta)
        step_max, s_max = 0.0, 0.0
        for i in range(d):
            s_new[i] = min(max(s[i] + delta[i], lower[i]), upper[i]) if ok else s[i]
            delta[i] = s_new[i] - s[i]  # the step actually taken
            step_max = max(step_max, abs(delta[i]))
            s_max = max(s_max, abs(s_new[i]))
        rho, actual, cost_new = -1.0, 0.0, cost
        if ok:
            axis_factors(s_new, coef, dcoef, centre, half_span, shape, val, der)
            manifold(Wa, shape, val, der, True, w_new, jt_new)
            predicted = cost
            for m in range(Da):
                r_new[m] = x[m] - w_new[m]
                lin = r[m]
                for i in range(d):
                    lin -= delta[i] * jt[i, m]
                predicted -= c[m] * lin * lin
            cost_new = _weighted_sq(c, r_new)
            actual = cost - cost_new
            if predicted > 0:
                rho = actual / predicted
        if rho > 0 and actual > 0:
            tiny_step = step_max <= xtol * (s_max + xtol)
            flat = actual <= ftol * cost
            s[:] = s_new
            w[:] = w_new
            jt[:, :] = jt_new
            r[:] = r_new
            cost = cost_new
            _normal_equations(jt, c, r, A, g)
            mu *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
            nu = 2.0
            converged = cost <= floor
            stalled = tiny_step or flat
        else:
            mu *= nu
            nu *= 2.0
            converged = mu > mu_max * scale  # no step decreases the cost any more
    return cost, iterations, converged


@njit(cache=True, nogil=True)
def value_factor(c, spread):  # pragma: no cover
    """The power of two ``4**-e`` that brings the weighted values' scale ``2**e`` to about 1.

    ``2**e`` is the root of the weighted mean of ``spread`` (the prototypes' variance per
    dimension). Multiplying the weights by a power of two is exact in floating point, so
    the search takes the same steps; only its absolute tolerances now meet values of
    order 1 (values in units of 1e-7 had a gradient below ``gtol`` at once, and the
    search answered its start node, "converged").
    """
    weighted, total = 0.0, 0.0
    for m in range(c.size):
        weighted += c[m] * spread[m]
        total += c[m]
    if not weighted > 0.0 or not np.isfinite(weighted):
        return 1.0
    e = np.round(0.5 * np.log2(weighted / total))
    return 2.0 ** (-2.0 * e)


@njit(cache=True, nogil=True)
def solve(X, C, starts, lower, upper, opts, coef, dcoef, centre, half_span, shape, Wa,
          spread, W, x_out, s_out, cost_out, iter_out, conv_out):  # pragma: no cover
    """Complete queries: the best of several searches each, then the full vector.

    Parameters
    ----------
    X, C : arrays, shape (B, Da)
        Targets and weights of the weighted dimensions (``Wa``'s columns).
    starts : array, shape (B, k, d)
        Starting points of the k searches of each query.
    Wa : array, shape (N * Da,); W : array, shape (N * D,)
        Prototypes restricted to the weighted dimensions, and all of them (flattened).
    spread : array, shape (Da,)
        The variance of ``Wa``'s columns over the nodes (the scale of the values).
    x_out (B, D), s_out (B, d), cost_out (B,), iter_out (B,), conv_out (B,)
        Receive the completed vector, best-match location, residual, iterations (summed
        over the starts) and the converged flag of the best start.

    Each query's weights are scaled to a largest of 1 for its search, and then by
    ``value_factor`` so the weighted values count as of order 1; its residual is scaled
    back. So the answer depends neither on the weights' overall scale nor on the unit of
    the values, while the search's absolute tolerances (``gtol``, the cost floor) would
    stop it at once for weights of 1e-15 or for values in units of 1e-7.
    """
    B, k, d = starts.shape
    n_max, Da, D = coef.shape[1], X.shape[1], x_out.shape[1]
    val, der = np.empty((d, n_max)), np.empty((d, n_max))
    s = np.empty(d)
    no_jt = np.empty((d, D))
    c = np.empty(Da)
    for b in range(B):
        x = np.empty(Da)
        c_max = 0.0
        for m in range(Da):
            x[m] = X[b, m] if C[b, m] > 0 else 0.0
            c_max = max(c_max, C[b, m])
        for m in range(Da):
            c[m] = C[b, m] / c_max
        factor = value_factor(c, spread)
        for m in range(Da):
            c[m] *= factor
        best, total = np.inf, 0
        for start in range(k):
            s[:] = starts[b, start]
            cost, iterations, converged = _search(x, c, s, lower, upper, opts, coef,
                                                  dcoef, centre, half_span, shape, Wa)
            total += iterations
            if cost < best or start == 0:
                best = cost
                s_out[b], cost_out[b], conv_out[b] = s, cost * c_max / factor, converged
        iter_out[b] = total
        axis_factors(s_out[b], coef, dcoef, centre, half_span, shape, val, der)
        manifold(W, shape, val, der, False, x_out[b], no_jt)
