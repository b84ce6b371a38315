"""The generated URDFs inside a headless pybullet world (forward kinematics and model-based IK).

pybullet is the model-based peer: it knows the arm's geometry exactly, while a PSOM only has
samples. Positions are read from the link-frame entries of ``getLinkState`` (indices 4 and 5),
never from index 0 (the centre of mass).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import pybullet

from sensorimotor.kinematics.urdf import TOOL_LINK_INDEX, write_urdf


@dataclass(frozen=True)
class IKSettings:
    """Arguments of ``calculateInverseKinematics``.

    The defaults (damping 0.01 per joint, 50 iterations, residual 1e-6) reach sub-millimetre
    accuracy on the PUMA. ``joint_damping=None`` passes no damping, so pybullet uses its
    own; ``IKSettings.pybullet_defaults()`` is pybullet's default call (20 iterations,
    residual 1e-4, its internal damping), which does not converge on the PUMA (``reproduce
    puma-position``: 191 of 200 targets missed by more than 1 mm).
    """

    joint_damping: float | None = 0.01
    max_iterations: int = 50
    residual_threshold: float = 1e-6

    @classmethod
    def pybullet_defaults(cls) -> IKSettings:
        """The arguments pybullet uses when none are given."""
        return cls(joint_damping=None, max_iterations=20, residual_threshold=1e-4)


class BulletArm:
    """One arm loaded from its generated URDF into a private ``pybullet.DIRECT`` client.

    Use as a context manager (``with BulletArm("puma560") as arm: ...``) so the client is
    disconnected afterwards.
    """

    def __init__(self, arm: str) -> None:
        self.arm = arm
        self.tool_link = TOOL_LINK_INDEX[arm]
        self.client = pybullet.connect(pybullet.DIRECT)
        path = write_urdf(arm)
        self.body = pybullet.loadURDF(str(path), useFixedBase=True, physicsClientId=self.client)
        path.unlink()
        path.parent.rmdir()
        self.n_joints = self.tool_link

    def __enter__(self) -> BulletArm:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Disconnect the pybullet client (idempotent)."""
        if self.client is not None and pybullet.isConnected(self.client):
            pybullet.disconnect(self.client)
        self.client = None

    def set_joints(self, q: np.ndarray) -> None:
        """Reset the joint angles to ``q`` (shape (n_joints,), radians)."""
        for j, angle in enumerate(np.asarray(q, dtype=float)):
            pybullet.resetJointState(self.body, j, float(angle), physicsClientId=self.client)

    def tool_pose(self, q: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Tool link frame as ``(position (3,), rotation matrix (3, 3))``, after setting ``q``."""
        if q is not None:
            self.set_joints(q)
        state = pybullet.getLinkState(self.body, self.tool_link, computeForwardKinematics=True,
                                      physicsClientId=self.client)
        rot = np.array(pybullet.getMatrixFromQuaternion(state[5])).reshape(3, 3)
        return np.array(state[4]), rot

    def fk(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Tool positions (B, 3) and rotations (B, 3, 3) for joint angles ``q`` (B, n_joints)."""
        poses = [self.tool_pose(row) for row in np.atleast_2d(q)]
        return np.array([p for p, _ in poses]), np.array([r for _, r in poses])

    def ik(
        self,
        positions: np.ndarray,
        start: np.ndarray,
        orientations: np.ndarray | None = None,
        settings: IKSettings | None = None,
    ) -> tuple[np.ndarray, float]:
        """Solve IK for each target with ``calculateInverseKinematics``, starting from ``start``.

        Parameters
        ----------
        positions : ndarray, shape (B, 3)
            Target tool positions.
        start : ndarray, shape (n_joints,)
            Joint angles set before every solve (e.g. the home pose).
        orientations : ndarray, shape (B, 3, 3), optional
            Target tool rotations; position-only IK when omitted.
        settings : IKSettings, optional

        Returns
        -------
        q : ndarray, shape (B, n_joints)
        seconds_per_solve : float
            Mean wall time of one ``calculateInverseKinematics`` call.
        """
        settings = settings or IKSettings()
        quats = None if orientations is None else [_quaternion(r) for r in orientations]
        out = np.empty((len(positions), self.n_joints))
        elapsed = 0.0
        for i, target in enumerate(np.asarray(positions, dtype=float)):
            self.set_joints(start)
            kwargs = {} if quats is None else {"targetOrientation": quats[i]}
            if settings.joint_damping is not None:
                kwargs["jointDamping"] = [settings.joint_damping] * self.n_joints
            t0 = time.perf_counter()
            sol = pybullet.calculateInverseKinematics(
                self.body, self.tool_link, target.tolist(),
                maxNumIterations=settings.max_iterations,
                residualThreshold=settings.residual_threshold, physicsClientId=self.client,
                **kwargs,
            )
            elapsed += time.perf_counter() - t0
            out[i] = sol[: self.n_joints]
        return out, elapsed / max(len(positions), 1)


def _quaternion(rot: np.ndarray) -> list[float]:
    """Rotation matrix (3, 3) to pybullet's quaternion order ``(x, y, z, w)``."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(rot).as_quat().tolist()
