"""Gabor masks optimised for class separation (paper Fig. 2a), by a Fisher criterion.

The paper tunes its filter masks so that the object classes separate better in feature
space.  Here the free parameters are those of the bank: every wavelength, the envelope
width per wavelength and the aspect ratio.  The criterion is the regularised Fisher
(LDA) ratio of the standardised features,

    J = trace((S_w + shrinkage I)^-1 S_b) / (C - 1),

with S_w, S_b the within- and between-class scatter matrices per sample; the shrinkage
keeps J finite when there are more features than samples.  J is maximised by
Nelder-Mead from the given bank and from seeded random starts (the parameter space has
many local optima, as the paper notes), in log-parameters inside box bounds.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import scipy.optimize

from sensorimotor.checks import as_generator
from sensorimotor.vision.errors import GaborConfigError
from sensorimotor.vision.gabor import GaborBankConfig


def fisher_criterion(X: np.ndarray, y: np.ndarray, shrinkage: float = 1.0) -> float:
    """Regularised Fisher ratio of features ``X`` (n, D) with labels ``y`` (n,)."""
    X = np.asarray(X, float)
    classes, idx = np.unique(np.asarray(y), return_inverse=True)
    if len(classes) < 2 or X.shape[0] != len(idx):
        raise GaborConfigError("the Fisher criterion needs >= 2 classes and one label per row")
    std = X.std(axis=0)
    Z = (X - X.mean(axis=0)) / np.where(std > 1e-12, std, 1.0)
    means = np.stack([Z[idx == c].mean(axis=0) for c in range(len(classes))])  # (C, D)
    counts = np.bincount(idx).astype(float)
    within = Z - means[idx]
    n = float(len(Z))
    # work in the sample space: D may exceed n
    Bw = within.T / np.sqrt(n)  # S_w = Bw Bw^T
    Bb = (means * np.sqrt(counts / n)[:, None]).T  # S_b = Bb Bb^T
    # (S_w + s I)^-1 = (I - Bw (s I + Bw^T Bw)^-1 Bw^T) / s   (Woodbury)
    gram = Bw.T @ Bw
    inner = np.linalg.solve(shrinkage * np.eye(gram.shape[0]) + gram, Bw.T @ Bb)
    solved = (Bb - Bw @ inner) / shrinkage
    return float(np.sum(Bb * solved) / (len(classes) - 1))


@dataclass(frozen=True)
class BankSearchSpace:
    """Box bounds of the optimised bank parameters."""

    wavelength: tuple[float, float] = (3.0, 40.0)
    sigma_per_wavelength: tuple[float, float] = (0.3, 1.2)
    gamma: tuple[float, float] = (0.3, 2.0)


def _to_vector(cfg: GaborBankConfig) -> np.ndarray:
    return np.log(np.r_[cfg.wavelengths, cfg.sigma_per_wavelength, cfg.gamma])


def _to_config(v: np.ndarray, base: GaborBankConfig) -> GaborBankConfig:
    e = np.exp(v)
    k = len(base.wavelengths)
    return replace(base, wavelengths=tuple(float(w) for w in np.sort(e[:k])),
                   sigma_per_wavelength=float(e[k]), gamma=float(e[k + 1]))


@dataclass
class BankSearchResult:
    """Outcome of :func:`optimise_bank`: the best bank, its criterion, the start's, a log."""

    config: GaborBankConfig
    criterion: float
    start_criterion: float
    evaluations: int
    history: list[tuple[float, GaborBankConfig]]


def optimise_bank(
    features: Callable[[GaborBankConfig], np.ndarray],
    labels: np.ndarray,
    base: GaborBankConfig,
    space: BankSearchSpace | None = None,
    n_starts: int = 3,
    max_evals: int = 40,
    shrinkage: float = 1.0,
    random_state=0,
    progress: Callable[[int, float], None] | None = None,
) -> BankSearchResult:
    """Maximise :func:`fisher_criterion` of ``features(config)`` over the bank parameters.

    Parameters
    ----------
    features : maps a bank configuration to the training feature matrix (n, D).
    labels : shape (n,), the training labels.
    base : the starting bank (its orientations and support are kept).
    n_starts : Nelder-Mead runs: one from ``base``, the others from random points.
    max_evals : function evaluations per run.
    progress : optional callback ``progress(evaluation, best_criterion)``.
    """
    space = space or BankSearchSpace()
    rng = as_generator(random_state, GaborConfigError)
    k = len(base.wavelengths)
    lo = np.log(np.r_[[space.wavelength[0]] * k, space.sigma_per_wavelength[0], space.gamma[0]])
    hi = np.log(np.r_[[space.wavelength[1]] * k, space.sigma_per_wavelength[1], space.gamma[1]])
    history: list[tuple[float, GaborBankConfig]] = []

    def objective(v: np.ndarray) -> float:
        cfg = _to_config(np.clip(v, lo, hi), base)
        j = fisher_criterion(features(cfg), labels, shrinkage)
        history.append((j, cfg))
        if progress is not None:
            progress(len(history), max(h[0] for h in history))
        return -j

    start_j = -objective(np.clip(_to_vector(base), lo, hi))
    starts = [np.clip(_to_vector(base), lo, hi)]
    starts += [rng.uniform(lo, hi) for _ in range(max(n_starts - 1, 0))]
    for x0 in starts:
        scipy.optimize.minimize(objective, x0, method="Nelder-Mead",
                                bounds=list(zip(lo, hi, strict=True)),
                                options={"maxfev": max_evals, "xatol": 1e-3, "fatol": 1e-4})
    best_j, best_cfg = max(history, key=lambda h: h[0])
    return BankSearchResult(best_cfg, best_j, start_j, len(history), history)
