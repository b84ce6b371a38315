"""Training by the paper's adaptation rules (4)-(6), in mini-batch epochs.

For a sample (x, y) with network output y_net(x) (at the training beta), node r moves by

    (4) dw_in_r  = eps1 h_r (x - w_in_r)
    (5) dw_out_r = eps2 h_r (y - y_net) + A_r dw_in_r
    (6) dA_r     = eps3 h_r (y - y_net) (x - w_in_r)^T / (||x - w_in_r||^2 + delta)

with h_r = 1 for the best-matching node and 0 elsewhere (the rules restricted to the
Voronoi cell), or h_r = g_r(x) in the activity-weighted variant.  The paper's (6) prints
x^T / ||x||^2; we use the deviation from the prototype, as in the original LLM rule of
Ritter, Martinetz and Schulten, so that (6) is the normalised LMS step on the node's own
linear model.  ``delta`` (1% of the squared distance scale) keeps (6) bounded for
samples lying on a prototype.

In a mini-batch the per-sample steps are computed with the parameters at the start of
the batch and summed per node, divided by max(sum_n h_nr, 1): a node hit by one sample
moves as in online learning, a node hit by many moves by their mean step.  All three
rates decay geometrically towards their end values, eps3 to a larger end value, so that
fine tuning is left to the A_r (as the paper advises).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sensorimotor.llm import network
from sensorimotor.llm.errors import InvalidParameterError
from sensorimotor.llm.validation import check_int, check_real


@dataclass(frozen=True)
class AdaptiveSchedule:
    """Epochs, mini-batch size and the geometric decay of eps1, eps2, eps3."""

    n_epochs: int = 30
    batch_size: int = 16
    eps_start: tuple[float, float, float] = (0.05, 0.5, 0.5)
    eps_end: tuple[float, float, float] = (0.001, 0.005, 0.05)

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise :class:`InvalidParameterError` unless every field is usable."""
        check_int("n_epochs", self.n_epochs, 1)
        check_int("batch_size", self.batch_size, 1)
        start = _three_rates("eps_start", self.eps_start)
        end = _three_rates("eps_end", self.eps_end)
        for a, b in zip(start, end, strict=True):
            if not (0.0 <= b <= a <= 1.0):
                raise InvalidParameterError(
                    f"learning rates must satisfy 0 <= eps_end <= eps_start <= 1; got {a}, {b}"
                )

    def rates(self, step: int, n_steps: int) -> np.ndarray:
        """(eps1, eps2, eps3) at ``step`` of ``n_steps``, decaying geometrically."""
        frac = step / max(n_steps - 1, 1)
        start = np.asarray(self.eps_start, float)
        end = np.asarray(self.eps_end, float)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(start > 0, np.maximum(end, 1e-12) / np.maximum(start, 1e-12), 0.0)
        return np.where(start > 0, start * ratio**frac, 0.0)


def _three_rates(name: str, rates) -> tuple[float, float, float]:
    if not isinstance(rates, (tuple, list, np.ndarray)) or len(rates) != 3:
        raise InvalidParameterError(
            f"{name} must be 3 learning rates (eps1, eps2, eps3), got {rates!r}"
        )
    return tuple(check_real(f"{name}[{i}]", r) for i, r in enumerate(rates))


@dataclass
class Params:
    """Mutable parameters of a network during training (shapes as in :mod:`network`)."""

    w_in: np.ndarray
    w_out: np.ndarray
    A: np.ndarray


def _batch_step(
    p: Params,
    X: np.ndarray,
    Y: np.ndarray,
    beta: float,
    scale: float,
    eps: np.ndarray,
    activity_weighted: bool,
) -> None:
    d = network.distances(X, p.w_in) / scale
    g = network.activities(d, beta)
    err = Y - network.blend(X, g, p.w_in, p.w_out, p.A)  # (B, M)
    h = g if activity_weighted else network.activities(d, np.inf)
    norm = np.maximum(h.sum(axis=0), 1.0)  # (N,)
    diff = X[:, None, :] - p.w_in[None, :, :]  # (B, N, L)
    delta = 0.01 * scale**2
    coef = h / ((diff**2).sum(-1) + delta)  # (B, N)
    dw_in = eps[0] * (h.T @ X - h.sum(axis=0)[:, None] * p.w_in) / norm[:, None]
    dA = eps[2] * np.einsum("nr,nm,nrl->rml", coef, err, diff) / norm[:, None, None]
    dw_out = eps[1] * (h.T @ err) / norm[:, None] + np.einsum("rml,rl->rm", p.A, dw_in)
    p.w_in += dw_in
    p.w_out += dw_out
    p.A += dA


def adapt(
    p: Params,
    X: np.ndarray,
    Y: np.ndarray,
    beta: float,
    scale: float,
    schedule: AdaptiveSchedule,
    rng: np.random.Generator,
    activity_weighted: bool = False,
    progress=None,
) -> Params:
    """Run ``schedule.n_epochs`` shuffled mini-batch epochs of rules (4)-(6) on ``p`` in place.

    Parameters
    ----------
    X : shape (n, L); Y : shape (n, M).
    beta : training inverse temperature (``inf`` for winner-take-all).
    scale : distance scale dividing d_r (see :mod:`network`).
    progress : optional callable ``progress(epoch)`` called after each epoch.
    """
    schedule.validate()
    n = X.shape[0]
    bs = min(schedule.batch_size, n)
    per_epoch = int(np.ceil(n / bs))
    n_steps = schedule.n_epochs * per_epoch
    step = 0
    for epoch in range(schedule.n_epochs):
        order = rng.permutation(n)
        for start in range(0, n, bs):
            idx = order[start : start + bs]
            eps = schedule.rates(step, n_steps)
            _batch_step(p, X[idx], Y[idx], beta, scale, eps, activity_weighted)
            step += 1
        if progress is not None:
            progress(epoch)
    return p
