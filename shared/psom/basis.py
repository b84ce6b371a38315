"""Tensor-product Lagrange basis of the PSOM (paper eq. 12), its values and derivatives.

Each 1-D Lagrange polynomial is stored by its coefficients in the scaled variable
``u = (s - centre) / half_span`` of its axis, which keeps the monomial form well
conditioned for the few nodes a PSOM axis has. The d-dimensional basis
``H(r, s) = prod_i L_i^{r_i}(s_i)`` and its gradient are formed by prefix and suffix
outer products, so one evaluation for B points costs about ``(d + 1) N B``
multiplications and no array of size ``B x d x N`` is formed more than once.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def _lagrange_coefficients(tau: np.ndarray) -> np.ndarray:
    """Lagrange polynomial coefficients (increasing powers) on nodes ``tau``, shape (n, n)."""
    n = tau.size
    coef = np.zeros((n, n))
    for j in range(n):
        others = np.delete(tau, j)
        denom = np.prod(tau[j] - others)
        coef[j] = np.poly(others)[::-1] / denom
    return coef


class LagrangeBasis:
    """The PSOM's basis functions on a cartesian grid of nodes.

    Parameters
    ----------
    nodes : sequence of d arrays, axis i of shape (n_i,)
        Node positions along each axis (already validated: distinct and finite).
    """

    def __init__(self, nodes: Sequence[np.ndarray]):
        self.nodes = [np.asarray(t, dtype=float) for t in nodes]
        self.shape = tuple(t.size for t in self.nodes)
        self.d = len(self.nodes)
        self.n_max = max(self.shape)
        self.centre = np.array([(t.max() + t.min()) / 2 for t in self.nodes])
        self.half_span = np.array([(t.max() - t.min()) / 2 for t in self.nodes])
        coef = np.zeros((self.d, self.n_max, self.n_max))
        for i, t in enumerate(self.nodes):
            n = t.size
            coef[i, :n, :n] = _lagrange_coefficients((t - self.centre[i]) / self.half_span[i])
        self.coef = coef  # (d, j, power)
        powers = np.arange(self.n_max)
        self.dcoef = np.ascontiguousarray(coef[:, :, 1:] * powers[1:])  # derivative's, in u
        self.shape_array = np.array(self.shape, dtype=np.int64)  # for the compiled search
        # For few points a gather is cheaper than the outer products (fewer numpy calls):
        # _gather[i, r] indexes L_i^{r_i} in the flattened (d * n_max) per-axis values.
        multi = np.indices(self.shape).reshape(self.d, -1)
        self._gather = multi + (np.arange(self.d) * self.n_max)[:, None]

    def axis_values(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """1-D basis values and derivatives along every axis.

        Parameters
        ----------
        s : array, shape (B, d)

        Returns
        -------
        values, derivatives : arrays, shape (B, d, n_max)
            ``values[b, i, j] = L_i^j(s[b, i])`` and its derivative with respect to
            ``s[b, i]``; entries with ``j >= n_i`` are zero.
        """
        u = (s - self.centre) / self.half_span  # (B, d)
        upow = u[..., None] ** np.arange(self.n_max)  # (B, d, p)
        values = np.einsum("bip,ijp->bij", upow, self.coef)
        derivs = np.einsum("bip,ijp->bij", upow[..., :-1], self.dcoef) / self.half_span[:, None]
        return values, derivs

    def evaluate(self, s: np.ndarray,
                 gradient: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        """Basis values ``H(r, s)`` and, optionally, their gradient.

        Parameters
        ----------
        s : array, shape (B, d)
        gradient : bool
            Whether to compute the gradient too.

        Returns
        -------
        H : array, shape (B, N)
            Basis values in C order of the grid.
        dH : array, shape (d, B, N), or None
            ``dH[i, b, r] = dH(r, s_b) / ds_i`` (axis-major).
        """
        values, derivs = self.axis_values(s)
        B = s.shape[0]
        if B * self.d <= 64:
            return self._evaluate_gathered(values, derivs, gradient)
        L = [values[:, i, :n] for i, n in enumerate(self.shape)]
        prefix = [np.ones((B, 1))]
        for i in range(self.d):
            prefix.append((prefix[-1][:, :, None] * L[i][:, None, :]).reshape(B, -1))
        H = prefix[-1]
        if not gradient:
            return H, None
        suffix = [np.ones((B, 1))]
        for i in reversed(range(self.d)):
            suffix.append((L[i][:, :, None] * suffix[-1][:, None, :]).reshape(B, -1))
        suffix.reverse()  # suffix[i] = L_i x ... x L_{d-1}; suffix[d] = ones
        # Axis-major layout: each dH[i] is contiguous, so the N-sized product is written in
        # place in one pass (half the time of forming it and copying it in, measured).
        dH = np.empty((self.d, B, H.shape[1]))
        for i, n in enumerate(self.shape):
            head = (prefix[i][:, :, None] * derivs[:, i, None, :n]).reshape(B, -1, 1)
            np.multiply(head, suffix[i + 1][:, None, :], out=dH[i].reshape(B, head.shape[1], -1))
        return H, dH

    def _evaluate_gathered(self, values: np.ndarray, derivs: np.ndarray, gradient: bool):
        """:meth:`evaluate` for a few points: gather all factors, then multiply them out."""
        B = values.shape[0]
        factors = values.reshape(B, -1)[:, self._gather]  # (B, d, N)
        H = factors.prod(axis=1)
        if not gradient:
            return H, None
        stack = np.repeat(factors[:, None], self.d, axis=1)  # (B, d, d, N)
        diag = np.arange(self.d)
        stack[:, diag, diag] = derivs.reshape(B, -1)[:, self._gather]
        return H, stack.prod(axis=2).transpose(1, 0, 2)
