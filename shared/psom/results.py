"""Results of PSOM completions."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Completion:
    """One associative completion.

    Attributes
    ----------
    x : array, shape (D,)
        The completed vector ``w(s)``: every component, given or not.
    s : array, shape (d,)
        The best-match location on the manifold.
    residual : float
        The weighted squared distance ``sum_i c_i (x_i - w_i(s))^2`` that was minimised.
    iterations : int
        Levenberg-Marquardt iterations (summed over starts when several were used).
    converged : bool
        Whether the search stopped on a convergence criterion rather than the iteration limit.
    underdetermined : bool
        Fewer positive weights than the intrinsic dimension d: the answer is one of many.
    """

    x: np.ndarray
    s: np.ndarray
    residual: float
    iterations: int
    converged: bool
    underdetermined: bool


@dataclass(frozen=True)
class BatchCompletion:
    """Completions of B queries; the same fields as :class:`Completion` with a leading axis B."""

    x: np.ndarray  # (B, D)
    s: np.ndarray  # (B, d)
    residual: np.ndarray  # (B,)
    iterations: np.ndarray  # (B,)
    converged: np.ndarray  # (B,)
    underdetermined: np.ndarray  # (B,)

    def __len__(self) -> int:
        return self.x.shape[0]

    def __getitem__(self, i: int) -> Completion:
        return Completion(
            x=self.x[i], s=self.s[i], residual=float(self.residual[i]),
            iterations=int(self.iterations[i]), converged=bool(self.converged[i]),
            underdetermined=bool(self.underdetermined[i]),
        )
