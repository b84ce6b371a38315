"""The simulated workcell: both arms and the toy table in one headless pybullet world.

:class:`~sensorimotor.sim.world.SimWorld` holds the PUMA 560 and the redundant arm
(loaded from the generated URDFs, placed and scaled by :class:`~sensorimotor.sim.arms.ArmSpec`)
beside a :class:`~sensorimotor.scenes.TableScene` with toys; joint commands move the arms
at bounded joint speed as the world is stepped; cameras render it.
"""

from sensorimotor.sim.arms import ArmSpec, default_arms
from sensorimotor.sim.errors import (
    JointCommandError,
    SimArgumentError,
    SimClosedError,
    SimError,
    UnknownSimArmError,
)
from sensorimotor.sim.motion import check_joints, step_towards
from sensorimotor.sim.world import ArmState, SimObject, SimWorld

__all__ = [
    "ArmSpec", "ArmState", "JointCommandError", "SimArgumentError", "SimClosedError",
    "SimError", "SimObject", "SimWorld",
    "UnknownSimArmError", "check_joints", "default_arms", "step_towards",
]
