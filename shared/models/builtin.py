"""The built-in PSOMs of the paper's robot experiments, built from forward kinematics.

Each factory samples the arm's kinematics at the grid nodes (the PSOM's only training data)
and returns a fitted :class:`~sensorimotor.psom.PSOM`. The search box for ``s`` is the
training box of joint angles (no extrapolation beyond it). Node spacings were chosen on
validation targets (seed 123, not the experiments' seed 0):

- ``puma-ik``: 3^6 nodes over HOME +- 45 deg, inset 10 % per side, 15-D
  (:data:`~sensorimotor.kinematics.puma.PUMA_DIMS`). Position NRMS about 0.029 on validation
  against 0.033 for Chebyshev and 0.072 for equidistant nodes.
- ``puma-position``: 5^3 nodes over the first three joints' box, inset 4 % per side, 6-D
  (theta1..theta3, x, y, z). Mean error about 0.083 mm (Chebyshev 0.092, equidistant 0.118).
  With 3^3 nodes the best inset is 12 % (mean 9.1 mm against 11.4 Chebyshev, 18.7 equidistant).
- ``redundant-arm``: 5^4 nodes over the paper's box [0,180]x[0,120]x[-120,0]x[-120,0] deg,
  inset 10 % for theta0 (nodes 18..162 deg) and 4 % for theta1..theta3, 10-D
  (:data:`~sensorimotor.kinematics.redundant_arm.ARM_DIMS`). theta0 dominates the error: five
  nodes over 180 deg interpolate cos/sin coarsely, worst near the borders. On 300 validation
  targets in front of the arm (theta0 33..138 deg, joint variance 0 reachable) the max error
  is 0.0075 equidistant, 0.0054 with a 4 % inset on all axes, 0.0035 with this choice; targets
  within 18 deg of the x-axis lie outside the theta0 node hull and are extrapolated.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from sensorimotor.errors import InvalidInputError
from sensorimotor.kinematics import puma, redundant_arm
from sensorimotor.models.spacing import axis_nodes
from sensorimotor.psom import PSOM, grid_points

PUMA_IK_INSET = 0.10
PUMA_POSITION_INSET = 0.04
PUMA_POSITION_INSETS = {3: 0.12, 5: 0.04}  # per node count, chosen on validation targets
REDUNDANT_ARM_INSET = (0.10, 0.04, 0.04, 0.04)


def _fit(nodes: list[np.ndarray], embed: Callable, dims: list[str], box: np.ndarray,
         n_starts: int) -> PSOM:
    bounds = [(float(lo), float(hi)) for lo, hi in box]
    return PSOM(nodes, bounds=bounds, n_starts=n_starts).fit(embed(grid_points(nodes)), dims=dims)


def puma_ik(n: int = 3, spacing: str = "inset", inset: float = PUMA_IK_INSET,
            n_starts: int = 1) -> PSOM:
    """The 6-D PUMA PSOM with ``n**6`` nodes in the 15-D pose embedding."""
    nodes = axis_nodes(puma.RANGES, n, spacing, inset)
    return _fit(nodes, puma.embed, puma.PUMA_DIMS, puma.RANGES, n_starts)


def puma_position(n: int = 5, spacing: str = "inset", inset: float | None = None,
                  n_starts: int = 1) -> PSOM:
    """The 3-D PUMA positioning PSOM with ``n**3`` nodes (theta1..theta3, x, y, z).

    ``inset`` defaults to :data:`PUMA_POSITION_INSETS` for ``n`` (else 4 %).
    """
    if inset is None:
        inset = PUMA_POSITION_INSETS.get(n, PUMA_POSITION_INSET)
    box = puma.RANGES[:3]
    nodes = axis_nodes(box, n, spacing, inset)
    return _fit(nodes, puma.embed_position, puma.POSITION_DIMS, box, n_starts)


def redundant_arm_psom(n: int = 5, spacing: str = "inset", inset=REDUNDANT_ARM_INSET,
                       n_starts: int = 1) -> PSOM:
    """The redundant arm's PSOM with ``n**4`` nodes in the 10-D embedding."""
    nodes = axis_nodes(redundant_arm.RANGES, n, spacing, inset)
    return _fit(nodes, redundant_arm.embed, redundant_arm.ARM_DIMS, redundant_arm.RANGES,
                n_starts)


def hand_posture() -> PSOM:
    """The hand-posture PSOM of paper section 7: 3^5 nodes, 13-D, 8 starts by default.

    See :mod:`sensorimotor.posture.model` (dimension names, fingertips, node inset). Imported
    here on use: the hand model pulls in pybullet.
    """
    from sensorimotor.posture import hand_posture_psom

    return hand_posture_psom()


BUILTIN_MODELS: dict[str, Callable[[], PSOM]] = {
    "puma-ik": puma_ik,
    "puma-position": puma_position,
    "redundant-arm": redundant_arm_psom,
    "hand-posture": hand_posture,
}


def build(name: str) -> PSOM:
    """Build the built-in model ``name`` (a key of :data:`BUILTIN_MODELS`)."""
    try:
        factory = BUILTIN_MODELS[name]
    except (KeyError, TypeError):  # TypeError: an unhashable name, e.g. a list
        raise InvalidInputError(
            f"unknown built-in model {name!r}; known: {', '.join(BUILTIN_MODELS)}"
        ) from None
    return factory()
