"""URDF descriptions of both arms, generated from the same tables as the numpy kinematics.

Each arm is a serial chain of :class:`ChainJoint` entries: a constant origin transform from the
parent link frame (URDF ``xyz`` then fixed-axis ``rpy``), then a rotation about ``axis``. A final
fixed joint carries the ``tool`` link whose frame is the numpy forward kinematics' end frame
(PUMA: last DH frame, i.e. the wrist centre; redundant arm: the tip). Every link has its inertial
origin at its link frame, so pybullet's centre-of-mass and link-frame positions coincide; still,
read the link-frame entries (``getLinkState(...)[4:6]``).

For the PUMA, URDF link ``i`` has the frame ``F_{i-1} Rz(theta_i)`` of the DH chain and joint
``i+1`` sits at ``Tz(d_i) Tx(a_i) Rx(alpha_i)``, i.e. ``xyz = (a_i, 0, d_i)`` and
``rpy = (alpha_i, 0, 0)``.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sensorimotor.kinematics import puma, redundant_arm
from sensorimotor.kinematics.errors import UnknownArmError

ARMS = ("puma560", "redundant_arm")
#: pybullet link index of the ``tool`` link (= number of revolute joints).
TOOL_LINK_INDEX = {"puma560": puma.N_JOINTS, "redundant_arm": redundant_arm.N_JOINTS}


@dataclass(frozen=True)
class ChainJoint:
    """One joint of a serial chain.

    ``xyz``/``rpy`` place the joint frame in the parent link frame; ``axis`` is the rotation
    axis in the joint frame (``None`` for the fixed tool joint); ``limits`` in radians;
    ``visual`` is the vector from this link's origin to the next joint (drawn as a cylinder).
    """

    name: str
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]
    axis: tuple[float, float, float] | None
    limits: tuple[float, float] = (0.0, 0.0)
    visual: tuple[float, float, float] = (0.0, 0.0, 0.0)


def puma_chain() -> list[ChainJoint]:
    """The PUMA 560 chain from :data:`puma.DH_A`, :data:`puma.DH_D`, :data:`puma.DH_ALPHA`."""
    joints = []
    for i in range(puma.N_JOINTS + 1):
        if i == 0:
            xyz, rpy = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
        else:
            xyz = (float(puma.DH_A[i - 1]), 0.0, float(puma.DH_D[i - 1]))
            rpy = (float(puma.DH_ALPHA[i - 1]), 0.0, 0.0)
        if i == puma.N_JOINTS:
            joints.append(ChainJoint("tool_joint", xyz, rpy, None))
            continue
        visual = (float(puma.DH_A[i]), 0.0, float(puma.DH_D[i]))
        lo, hi = (float(v) for v in puma.JOINT_LIMITS[i])
        joints.append(ChainJoint(f"joint{i + 1}", xyz, rpy, (0.0, 0.0, 1.0), (lo, hi), visual))
    return joints


def redundant_arm_chain() -> list[ChainJoint]:
    """The 4-DOF arm's chain from :data:`redundant_arm.LINK_LENGTHS` and its ranges.

    ``theta0`` turns about z; ``theta1..theta3`` about the arm plane's ``-y`` axis, so positive
    angles raise the links (local x) towards +z.
    """
    lengths = [0.0, 0.0, *(float(v) for v in redundant_arm.LINK_LENGTHS)]
    axes = [(0.0, 0.0, 1.0)] + [(0.0, -1.0, 0.0)] * 3
    joints = []
    for i in range(redundant_arm.N_JOINTS):
        lo, hi = (float(v) for v in redundant_arm.RANGES[i])
        joints.append(
            ChainJoint(f"joint{i}", (lengths[i], 0.0, 0.0), (0.0, 0.0, 0.0), axes[i], (lo, hi),
                       (lengths[i + 1], 0.0, 0.0))
        )
    joints.append(ChainJoint("tool_joint", (lengths[-1], 0.0, 0.0), (0.0, 0.0, 0.0), None))
    return joints


def chain(arm: str) -> list[ChainJoint]:
    """The chain of ``arm`` (one of :data:`ARMS`)."""
    if arm == "puma560":
        return puma_chain()
    if arm == "redundant_arm":
        return redundant_arm_chain()
    raise UnknownArmError(arm, list(ARMS))


def _fmt(v: tuple[float, ...]) -> str:
    return " ".join(f"{x:.17g}" for x in v)


def _link(name: str, visual: tuple[float, float, float], mass: float = 1.0) -> str:
    vec = np.asarray(visual)
    length = float(np.linalg.norm(vec))
    geometry = ""
    if length > 1e-9:
        u = vec / length
        rpy = (0.0, float(np.arctan2(np.hypot(u[0], u[1]), u[2])), float(np.arctan2(u[1], u[0])))
        geometry = (
            f'    <visual><origin xyz="{_fmt(tuple(vec / 2))}" rpy="{_fmt(rpy)}"/>\n'
            f'      <geometry><cylinder radius="0.02" length="{length:.17g}"/></geometry>\n'
            f'      <material name="grey"><color rgba="0.6 0.6 0.65 1"/></material></visual>\n'
        )
    return (
        f'  <link name="{name}">\n'
        f'    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="{mass}"/>\n'
        f'      <inertia ixx="1e-3" iyy="1e-3" izz="1e-3" ixy="0" ixz="0" iyz="0"/></inertial>\n'
        f"{geometry}  </link>\n"
    )


def urdf_text(arm: str) -> str:
    """The URDF document of ``arm`` (one of :data:`ARMS`) as a string."""
    joints = chain(arm)
    parts = [f'<?xml version="1.0"?>\n<robot name="{arm}">\n', _link("base_link", (0, 0, 0), 0.0)]
    parent = "base_link"
    for k, j in enumerate(joints):
        child = "tool" if j.axis is None else f"link{k + 1}"
        kind = "fixed" if j.axis is None else "revolute"
        body = f'    <origin xyz="{_fmt(j.xyz)}" rpy="{_fmt(j.rpy)}"/>\n'
        body += f'    <parent link="{parent}"/>\n    <child link="{child}"/>\n'
        if j.axis is not None:
            body += f'    <axis xyz="{_fmt(j.axis)}"/>\n'
            body += (f'    <limit lower="{j.limits[0]:.17g}" upper="{j.limits[1]:.17g}" '
                     f'effort="100" velocity="3"/>\n')
        parts.append(f'  <joint name="{j.name}" type="{kind}">\n{body}  </joint>\n')
        parts.append(_link(child, j.visual, 0.1 if j.axis is None else 1.0))
        parent = child
    parts.append("</robot>\n")
    return "".join(parts)


def write_urdf(arm: str, path: str | Path | None = None) -> Path:
    """Write the URDF of ``arm`` to ``path`` (default: a fresh temporary file); return the path.

    The returned path can be passed to ``pybullet.loadURDF`` directly.
    """
    text = urdf_text(arm)
    if path is None:
        directory = Path(tempfile.mkdtemp(prefix="sensorimotor-urdf-"))
        path = directory / f"{arm}.urdf"
    path = Path(path)
    path.write_text(text)
    return path
