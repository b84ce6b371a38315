"""Posture from four observed fingertips: the PSOM in the reverse direction, with remedies.

The best-match search (paper eq. 10) minimises the squared pixel distance between the
observed fingertips and the PSOM's fingertip components over the 5-D posture ``s``; the
posture components of ``w(s)`` are the answer. The search is local, and the map from
posture to four projected tips has competing minima (mostly the near-mirror pitch, tilted
towards instead of away from the camera, which projects almost the same tips): a search
from the one best discrete node ends in the wrong one for 0.4-1 % of exact observations
(paper: "about 3 %"). The remedies measured (``sensorimotor reproduce hand-posture``
reports all of them):

- ``"single"``: one start at the best discrete node (the paper's PSOM);
- ``"multistart"``: start at the ``n_starts`` best discrete nodes, keep the lowest residual;
- ``"restart"``: one start, and only where the residual exceeds ``restart_residual`` px^2
  a second search from the ``n_starts`` best nodes (the residual check);
- ``"ensemble"``: the paper's suggestion, PSOMs trained on different grids (node insets
  :data:`ENSEMBLE_INSETS`, 243 samples each); every member proposes its one-start
  answer, and the proposal with the lowest residual summed over all members wins.

On 3000 validation hands (seed 321; 3-D fingertip error > 20 mm counted as wrong) with
exact tips: single 0.43 %, 2 starts 0.17 %, 4 and 8 starts 0.03 % (the same as a search
started at the true posture), restart at 0.5 px^2 0.03 % with 1.1 searches per query,
ensemble 0.13 % with three times the samples. With 1 px noise or zoom-located tips
most residuals are above any useful threshold, so the restart costs about as much as the
multi-start. Default: 8 starts (1.8 ms per query in a batch, one core), which on
every input left no search failure, only the wrong postures the tips themselves allow.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sensorimotor.checks import is_integer, is_real
from sensorimotor.hand import ParamRanges
from sensorimotor.posture.errors import EstimatorConfigError, EstimatorNotFittedError
from sensorimotor.posture.model import (
    DIMS,
    INSET,
    N_PARAMS,
    N_STARTS,
    as_tip_vectors,
    hand_posture_psom,
)
from sensorimotor.psom import PSOM

REMEDIES = ("single", "multistart", "restart", "ensemble")
ENSEMBLE_INSETS: tuple[float, ...] = (INSET, 0.04, 0.20)
RESTART_RESIDUAL = 0.5
"""Residual (px^2, summed over the 8 tip coordinates) above which ``"restart"`` searches again."""


@dataclass(frozen=True)
class PostureEstimate:
    """Estimated postures of B observations.

    Attributes
    ----------
    params : array, shape (B, 5), ``open, fist, grip, roll, pitch`` (roll and pitch in rad).
    tips : array, shape (B, 4, 2), the PSOM's fingertips at the estimate (px).
    residual : array, shape (B,), squared pixel distance of ``tips`` to the observation.
    searches : array, shape (B,), best-match searches (starts) spent on each observation.
    """

    params: np.ndarray
    tips: np.ndarray
    residual: np.ndarray
    searches: np.ndarray


class PostureEstimator:
    """Hand posture from four fingertip positions by the hand-posture PSOM.

    Parameters
    ----------
    remedy : one of :data:`REMEDIES`.
    n_starts : starts of ``"multistart"`` and of the second search of ``"restart"``.
    restart_residual : threshold (px^2) of the residual check of ``"restart"``.
    ensemble_insets : node insets of the ensemble members (``"ensemble"`` only).
    ranges : the hand model's parameter ranges (default :class:`ParamRanges`).

    Attributes
    ----------
    psoms_ : list of fitted :class:`~sensorimotor.psom.PSOM` (one unless ``"ensemble"``).
    """

    def __init__(self, remedy: str = "multistart", n_starts: int = N_STARTS,
                 restart_residual: float = RESTART_RESIDUAL,
                 ensemble_insets: tuple[float, ...] = ENSEMBLE_INSETS,
                 ranges: ParamRanges | None = None) -> None:
        if remedy not in REMEDIES:
            raise EstimatorConfigError(f"unknown remedy {remedy!r}; use one of {REMEDIES}")
        if not (is_integer(n_starts) and n_starts >= 1):
            raise EstimatorConfigError(f"n_starts must be an integer >= 1, got {n_starts!r}")
        if not (is_real(restart_residual) and restart_residual >= 0):
            raise EstimatorConfigError(f"restart_residual must be a number >= 0, got "
                                       f"{restart_residual!r}")
        if not (isinstance(ensemble_insets, tuple | list)
                and all(is_real(v) for v in ensemble_insets)):
            raise EstimatorConfigError(f"ensemble_insets must be a tuple of numbers, got "
                                       f"{ensemble_insets!r}")
        if remedy == "ensemble" and len(ensemble_insets) < 1:
            raise EstimatorConfigError("an ensemble needs at least one member inset")
        self.remedy = remedy
        self.n_starts = int(n_starts)
        self.restart_residual = float(restart_residual)
        self.ensemble_insets = tuple(ensemble_insets)
        self.ranges = ranges

    def fit(self, psom: PSOM | None = None) -> PostureEstimator:
        """Build the PSOM(s) from the hand model; ``psom`` replaces the first member."""
        if psom is not None and not isinstance(psom, PSOM):
            raise EstimatorConfigError(f"psom must be a fitted PSOM or None, got {psom!r}")
        if psom is not None and list(getattr(psom, "dims_", None) or []) != list(DIMS):
            # said here, not at estimate() about a 13-component vector never passed
            raise EstimatorConfigError(f"psom must be a hand-posture PSOM with dims "
                                       f"{list(DIMS)}, got dims {getattr(psom, 'dims_', None)}")
        insets = self.ensemble_insets if self.remedy == "ensemble" else (INSET,)
        self.psoms_ = [psom if (i == 0 and psom is not None) else
                       hand_posture_psom(inset=inset, ranges=self.ranges)
                       for i, inset in enumerate(insets)]
        return self

    @property
    def samples(self) -> int:
        """Forward-transform samples the estimator was built from (243 per PSOM)."""
        return int(sum(p.prototypes_.shape[0] for p in self._members()))

    def _members(self) -> list[PSOM]:
        if not hasattr(self, "psoms_"):
            raise EstimatorNotFittedError("the estimator is not fitted; call fit() first")
        return self.psoms_

    def estimate(self, tips: np.ndarray) -> PostureEstimate:
        """Estimate the postures of observed fingertips.

        Parameters
        ----------
        tips : array, shape (B, 4, 2) or (B, 8)
            Pixel positions ``(u, v)`` of thumb, index, middle and little fingertip.

        Returns
        -------
        PostureEstimate
        """
        obs = as_tip_vectors(tips)
        members = self._members()
        if self.remedy == "ensemble":
            return _ensemble(members, obs)
        psom = members[0]
        first = 1 if self.remedy in ("single", "restart") else self.n_starts
        s, w, res = _search(psom, obs, first)
        searches = np.full(len(obs), min(first, psom.prototypes_.shape[0]))
        if self.remedy == "restart":
            again = np.flatnonzero(res > self.restart_residual)
            if again.size:
                s2, w2, res2 = _search(psom, obs[again], self.n_starts)
                better = res2 < res[again]
                idx = again[better]
                s[idx], w[idx], res[idx] = s2[better], w2[better], res2[better]
                searches[again] += self.n_starts
        return PostureEstimate(params=s, tips=w.reshape(-1, 4, 2), residual=res,
                               searches=searches)


def _search(psom: PSOM, obs: np.ndarray, n_starts: int):
    """Best-match search for tips ``obs`` (B, 8): postures (B, 5), tips (B, 8), residuals (B,)."""
    X = np.concatenate([np.full((len(obs), N_PARAMS), np.nan), obs], axis=1)
    b = psom.complete_batch(X, n_starts=n_starts)
    return b.x[:, :N_PARAMS].copy(), b.x[:, N_PARAMS:].copy(), b.residual.copy()


def _ensemble(members: list[PSOM], obs: np.ndarray) -> PostureEstimate:
    """Each member proposes its one-start posture; the lowest summed member residual wins."""
    proposals = np.stack([_search(p, obs, 1)[0] for p in members], axis=1)  # (B, M, 5)
    B, M = proposals.shape[:2]
    flat = proposals.reshape(B * M, N_PARAMS)
    score = np.zeros(B * M)
    for p in members:
        tips = p.value(flat)[:, N_PARAMS:]
        score += ((tips - np.repeat(obs, M, axis=0)) ** 2).sum(axis=1)
    best = np.argmin(score.reshape(B, M), axis=1)
    s = proposals[np.arange(B), best]
    w = members[0].value(s)[:, N_PARAMS:]
    res = ((w - obs) ** 2).sum(axis=1)
    return PostureEstimate(params=s, tips=w.reshape(-1, 4, 2), residual=res,
                           searches=np.full(B, M))
