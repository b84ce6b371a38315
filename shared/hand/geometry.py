"""Dimensions of the synthetic hand: a palm, a forearm and five fingers of three phalanges.

All lengths are in metres and given in the *hand frame*: origin at the palm centre,
``x`` across the palm towards the thumb, ``y`` along the arm towards the fingers, ``z``
out of the palm (towards the camera when the hand is not rotated). Each finger is a
chain of four revolute joints: ``j0`` about the base frame's ``z`` (abduction, in the
palm plane), then ``j1``, ``j2``, ``j3`` about the local ``x`` (flexion; positive angles
curl the finger towards ``+z``). Every phalanx is a capsule along its local ``y`` from the
joint to the next joint; the thumb's phalanges are metacarpal, proximal and distal, and a
fixed ``twist`` about the thumb's axis after the metacarpal turns its flexion axis so
that flexion swings the thumb across the palm towards the index finger.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

FINGERS: tuple[str, ...] = ("thumb", "index", "middle", "ring", "little")
"""Finger names in the order used by every array of this package (index finger = 1)."""


@dataclass(frozen=True)
class FingerGeometry:
    """One finger.

    Attributes
    ----------
    base : (3,) position of the first joint in the hand frame (m).
    yaw : fixed rotation (rad) of the finger's base frame about the palm normal ``z``.
    lengths : lengths (m) of the three phalanges, joint to joint; the fingertip
        landmark is the centre of the distal capsule's end cap, ``lengths[2]`` beyond the
        last joint.
    radius : capsule radius (m).
    twist : fixed rotation (rad) about the finger axis between phalanx 1 and 2.
    """

    base: tuple[float, float, float]
    yaw: float
    lengths: tuple[float, float, float]
    radius: float
    twist: float = 0.0


def _default_fingers() -> tuple[FingerGeometry, ...]:
    return (
        FingerGeometry((0.030, -0.030, 0.0), np.radians(-40.0), (0.040, 0.032, 0.026), 0.0100,
                       twist=np.radians(-70.0)),
        FingerGeometry((0.027, 0.045, 0.0), 0.0, (0.040, 0.024, 0.019), 0.0085),
        FingerGeometry((0.009, 0.047, 0.0), 0.0, (0.045, 0.028, 0.020), 0.0088),
        FingerGeometry((-0.009, 0.045, 0.0), 0.0, (0.042, 0.027, 0.019), 0.0082),
        FingerGeometry((-0.027, 0.040, 0.0), 0.0, (0.034, 0.020, 0.017), 0.0072),
    )


@dataclass(frozen=True)
class HandGeometry:
    """The whole hand: five fingers (thumb first), a box palm and a capsule forearm.

    Attributes
    ----------
    fingers : five :class:`FingerGeometry`, in the order of :data:`FINGERS`.
    palm_half_extents : (3,) half sizes of the palm box (m), centred at the origin.
    forearm_radius, forearm_length : the forearm capsule, running from the wrist
        (lower palm edge) along ``-y``.
    """

    fingers: tuple[FingerGeometry, ...] = field(default_factory=_default_fingers)
    palm_half_extents: tuple[float, float, float] = (0.040, 0.046, 0.012)
    forearm_radius: float = 0.027
    forearm_length: float = 0.20
