"""Where each arm stands in the workcell, how large it is, and its rest poses.

The table of :class:`~sensorimotor.scenes.TableScene` has its centre at (0.5, 0) and its
top at z = 0.625 m; the demo reaches 10 cm above toys within 15 cm of the centre, so
targets lie in the box (0.5 +- 0.15, 0 +- 0.15, 0.725).

- ``puma``: the PUMA 560 on a pedestal off the table's -x end. Its base is placed so that
  that box lies in the base frame around (0.55, -0.10, -0.15), where the
  ``puma-position`` PSOM's training box (home +- 45 deg) holds every target with at least
  13 deg to spare on every joint (checked by bounded least-squares IK on a 4 x 4 grid of
  the box).
- ``redundant``: the paper's 4-link arm (link lengths 1.0, 0.8, 0.7) scaled by 0.25 to
  the table (0.25, 0.2, 0.175 m), standing off the table's -y side at the targets'
  height, so targets lie in front of it (theta0 between about 60 and 120 deg), where the
  ``redundant-arm`` PSOM is accurate to below a millimetre at this scale.

``park`` poses keep every link out of the table camera's view (a test renders them).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from sensorimotor.kinematics import puma, redundant_arm
from sensorimotor.kinematics.urdf import TOOL_LINK_INDEX, chain


@dataclass(frozen=True)
class ArmSpec:
    """One arm of the workcell.

    Attributes
    ----------
    name : the arm's key chunk (``<ns>/arm/<name>/...``).
    urdf : which generated URDF (``puma560`` or ``redundant_arm``).
    base_position : (x, y, z) of the base frame in the world (m).
    base_yaw : rotation of the base frame about the world z axis (rad).
    scale : the URDF's lengths are multiplied by this (pybullet ``globalScaling``).
    park : joint angles (rad) out of the table camera's view; the arm starts there.
    max_speed : largest joint speed (rad/s).
    model : the PSOM model that inverts this arm's kinematics.
    joint_names : names of the revolute joints, base first.
    """

    name: str
    urdf: str
    base_position: tuple[float, float, float]
    base_yaw: float = 0.0
    scale: float = 1.0
    park: tuple[float, ...] = ()
    max_speed: float = 2.0
    model: str = ""
    joint_names: tuple[str, ...] = field(default=())

    @property
    def n_joints(self) -> int:
        return TOOL_LINK_INDEX[self.urdf]

    @property
    def limits(self) -> np.ndarray:
        """Joint limits (n, 2) in radians, from the URDF chain."""
        return np.array([j.limits for j in chain(self.urdf) if j.axis is not None])

    @property
    def base_rotation(self) -> np.ndarray:
        """Base frame axes in world coordinates, shape (3, 3)."""
        return Rotation.from_euler("z", self.base_yaw).as_matrix()

    @property
    def base_quaternion(self) -> np.ndarray:
        """The base orientation as (x, y, z, w)."""
        return Rotation.from_euler("z", self.base_yaw).as_quat()

    def to_base(self, points) -> np.ndarray:
        """World points (n, 3) -> the arm's kinematic units (base frame / scale), (n, 3)."""
        pts = np.atleast_2d(np.asarray(points, float)) - np.asarray(self.base_position)
        return pts @ self.base_rotation / self.scale

    def to_world(self, points) -> np.ndarray:
        """The inverse of :meth:`to_base`, (n, 3) -> (n, 3)."""
        pts = np.atleast_2d(np.asarray(points, float)) * self.scale
        return pts @ self.base_rotation.T + np.asarray(self.base_position)


PUMA_PARK = (np.deg2rad(150.0), np.pi / 4, -np.pi, 0.0, np.pi / 4, 0.0)
REDUNDANT_PARK = (0.0, np.deg2rad(100.0), np.deg2rad(-100.0), np.deg2rad(-80.0))


def default_arms() -> tuple[ArmSpec, ArmSpec]:
    """The PUMA and the redundant arm of the workcell (see the module documentation)."""
    return (
        ArmSpec("puma", "puma560", (-0.05, 0.10, 0.875), park=tuple(PUMA_PARK),
                model="puma-position", joint_names=tuple(puma.PUMA_DIMS[:6])),
        ArmSpec("redundant", "redundant_arm", (0.5, -0.35, 0.725), scale=0.25,
                park=tuple(REDUNDANT_PARK), model="redundant-arm",
                joint_names=tuple(redundant_arm.ARM_DIMS[:4])),
    )
