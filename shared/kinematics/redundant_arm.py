"""The redundant 4-DOF arm of the paper's section 6, vectorized.

The base sits at the origin. ``theta0`` turns the arm plane about the vertical z-axis; in that
vertical plane three coplanar links of lengths 1.0, 0.8 and 0.7 follow, joined by the revolute
joints ``theta1`` (base link, about the horizontal axis through the origin), ``theta2`` and
``theta3``. The link directions in the arm plane are the absolute elevations
``phi1 = theta1``, ``phi2 = theta1 + theta2``, ``phi3 = theta1 + theta2 + theta3`` (positive
upwards), so the tip lies at radial distance ``r = sum L_k cos(phi_k)`` and height
``z = sum L_k sin(phi_k)``, and ``(x, y) = r (cos theta0, sin theta0)``.

The 10-D embedding (:data:`ARM_DIMS`) adds three cost features:

- ``joint_variance``: variance of ``theta2`` and ``theta3``, ``((theta2 - theta3) / 2) ** 2``;
- ``middle_elevation``: signed angle of the middle link against the horizontal, ``phi2``;
- ``distal_from_vertical``: signed angle of the distal link against the downward vertical,
  ``phi3 + pi/2`` (0 when the distal link points straight down).

All three are polynomials of degree <= 2 in the joint angles, so a PSOM with >= 3 nodes per
axis represents them exactly; only x, y, z are approximated.
"""

from __future__ import annotations

import numpy as np

from sensorimotor.kinematics.joints import as_joint_batch, sample_box

N_JOINTS = 4
LINK_LENGTHS = np.array([1.0, 0.8, 0.7])
#: Training box of the paper, radians, shape (4, 2): [0,180] x [0,120] x [-120,0] x [-120,0] deg.
RANGES = np.deg2rad(np.array([[0.0, 180.0], [0.0, 120.0], [-120.0, 0.0], [-120.0, 0.0]]))
ARM_DIMS = [
    "theta0", "theta1", "theta2", "theta3", "x", "y", "z",
    "joint_variance", "middle_elevation", "distal_from_vertical",
]  # fmt: skip


def link_elevations(q: np.ndarray) -> np.ndarray:
    """Absolute elevations ``phi1, phi2, phi3`` of the three links, shape (B, 3) or (3,)."""
    qb, single = as_joint_batch(q, N_JOINTS)
    phi = np.cumsum(qb[:, 1:], axis=1)
    return phi[0] if single else phi


def link_points(q: np.ndarray) -> np.ndarray:
    """Base, the two elbows and the tip, shape (B, 4, 3) (or (4, 3)), for drawing."""
    qb, single = as_joint_batch(q, N_JOINTS)
    phi = link_elevations(qb)
    r = np.concatenate([np.zeros((len(qb), 1)), np.cumsum(LINK_LENGTHS * np.cos(phi), 1)], 1)
    z = np.concatenate([np.zeros((len(qb), 1)), np.cumsum(LINK_LENGTHS * np.sin(phi), 1)], 1)
    c, s = np.cos(qb[:, :1]), np.sin(qb[:, :1])
    pts = np.stack([r * c, r * s, z], axis=-1)
    return pts[0] if single else pts


def fk(q: np.ndarray) -> np.ndarray:
    """Tip position, shape (B, 3) or (3,).

    Parameters
    ----------
    q : array-like, shape (B, 4) or (4,)
        Joint angles ``theta0..theta3`` in radians.
    """
    pts = link_points(q)
    return pts[..., -1, :]


def features(q: np.ndarray) -> np.ndarray:
    """The cost features ``joint_variance, middle_elevation, distal_from_vertical``.

    Parameters
    ----------
    q : array-like, shape (B, 4) or (4,)

    Returns
    -------
    f : ndarray, shape (B, 3) or (3,)
    """
    qb, single = as_joint_batch(q, N_JOINTS)
    phi = link_elevations(qb)
    f = np.stack(
        [((qb[:, 2] - qb[:, 3]) / 2.0) ** 2, phi[:, 1], phi[:, 2] + np.pi / 2], axis=1
    )
    return f[0] if single else f


def embed(q: np.ndarray) -> np.ndarray:
    """The 10-D embedding in the order of :data:`ARM_DIMS`, shape (B, 10) or (10,)."""
    qb, single = as_joint_batch(q, N_JOINTS)
    w = np.concatenate([qb, fk(qb), features(qb)], axis=1)
    return w[0] if single else w


def sample_joints(n: int, rng: np.random.Generator | int | None = None) -> np.ndarray:
    """Joint angles drawn uniformly from the training box, shape (n, 4).

    ``n`` is an integer >= 0; ``rng`` a seed (integer >= 0), None or a numpy Generator
    (used as is). Otherwise :class:`~sensorimotor.kinematics.errors.SamplingArgumentError`.
    """
    return sample_box(n, rng, RANGES)
