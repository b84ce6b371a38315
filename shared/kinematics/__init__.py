"""Forward kinematics of the paper's two arms (PUMA 560, redundant 4-link arm) and their URDFs.

Everything is vectorized over a leading batch axis: joint arrays have shape ``(B, n_joints)``
in radians, lengths are in metres (PUMA) or the paper's units (redundant arm).
"""

from sensorimotor.kinematics import puma, redundant_arm
from sensorimotor.kinematics.errors import (
    JointArrayShapeError,
    JointArrayValueError,
    KinematicsError,
    SamplingArgumentError,
    UnknownArmError,
)

__all__ = [
    "puma", "redundant_arm", "KinematicsError", "JointArrayShapeError", "JointArrayValueError",
    "SamplingArgumentError", "UnknownArmError",
]
