"""The workcell as one headless pybullet world: arms, table, toys, stepping, rendering.

Arms move kinematically: each :meth:`SimWorld.step` moves every arm's joints towards
its target along a straight joint-space line at its bounded speed
(:func:`~sensorimotor.sim.motion.step_towards`), sets them, and steps pybullet (the toys
are static bodies on the table; the arms have no collision shapes). The same command
sequence therefore always gives the same poses, which is what replay needs. A second,
private pybullet client holds copies of the arms for :meth:`SimWorld.fk`, so that asking
where some joints would put the tool never moves the arm that is seen.

Every method takes the world's lock (pybullet clients are not thread-safe), closing
too; after :meth:`SimWorld.close` every method raises :class:`SimClosedError`.
:meth:`SimWorld.wait_settled` waits on a condition the stepping notifies.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pybullet as p

from sensorimotor.checks import is_real
from sensorimotor.kinematics.urdf import write_urdf
from sensorimotor.scenes.camera import CameraInfo, Lighting
from sensorimotor.scenes.footprint import footprint_centre
from sensorimotor.scenes.layout import Placement, place
from sensorimotor.scenes.toys import Frame, TableScene
from sensorimotor.sim.arms import ArmSpec, default_arms
from sensorimotor.sim.errors import (
    JointCommandError,
    SimArgumentError,
    SimClosedError,
    UnknownSimArmError,
)
from sensorimotor.sim.motion import check_joints, step_towards


@dataclass
class SimObject:
    """Ground truth of one toy: ``position`` is its body origin, ``centre`` its footprint
    centroid (:mod:`sensorimotor.scenes.footprint`), both (3,) on the table top."""

    id: int
    class_name: str
    position: np.ndarray
    centre: np.ndarray
    yaw: float
    scale: float


@dataclass
class ArmState:
    """One arm now: joints and target (n,), whether it moves, the id of the command it
    follows, the tool pose (position (3,), quaternion (x, y, z, w)) and the sim time (s)."""

    name: str
    joints: np.ndarray
    target: np.ndarray
    moving: bool
    command: int
    tool_position: np.ndarray
    tool_orientation: np.ndarray
    time: float


class _Arm:
    def __init__(self, spec: ArmSpec, client: int, shadow: int) -> None:
        self.spec = spec
        self.limits = spec.limits
        path = write_urdf(spec.urdf)
        try:
            kwargs = {"basePosition": list(spec.base_position),
                      "baseOrientation": spec.base_quaternion.tolist(), "useFixedBase": True,
                      "globalScaling": spec.scale}
            self.body = p.loadURDF(str(path), physicsClientId=client, **kwargs)
            self.shadow = p.loadURDF(str(path), physicsClientId=shadow, **kwargs)
        finally:
            path.unlink()
            path.parent.rmdir()
        park = check_joints(spec.park or np.zeros(spec.n_joints), self.limits, "park")
        self.joints = park.copy()
        self.target = park.copy()
        self.speed = spec.max_speed
        self.command = 0


class SimWorld:
    """Both arms and a toy table in a private ``pybullet.DIRECT`` client.

    Parameters
    ----------
    arms : the arms (default :func:`~sensorimotor.sim.arms.default_arms`).
    layout : the toys on the table (static bodies).
    table_position : (x, y) of the table centre.

    Use as a context manager or call :meth:`close`.
    """

    def __init__(self, arms: Sequence[ArmSpec] | None = None,
                 layout: Sequence[Placement] = (), table_position=(0.5, 0.0)) -> None:
        specs = list(arms if arms is not None else default_arms())
        names = [spec.name for spec in specs]
        if len(set(names)) != len(names):
            raise SimArgumentError(f"two arms of one name: {names}; each needs its own")
        self.lock = threading.RLock()
        self._changed = threading.Condition(self.lock)
        self.closed = False
        self.client = p.connect(p.DIRECT)
        self._shadow = p.connect(p.DIRECT)
        self.time = 0.0
        try:
            self.table = TableScene(client=self.client, table_position=table_position)
            # The floor lies below the table top and never shows in the table camera (the
            # frames are pixel-identical without it), but costs a third of each render.
            p.removeBody(self.table.plane_id, physicsClientId=self.client)
            self._toys = list(layout)
            self._bodies = place(self.table, self._toys)
            self._arms = {spec.name: _Arm(spec, self.client, self._shadow) for spec in specs}
            for arm in self._arms.values():
                self._set(arm.body, arm.joints, self.client)
        except BaseException:
            self.close()
            raise

    # -- description -------------------------------------------------------------------------
    @property
    def arm_names(self) -> list[str]:
        return list(self._arms)

    def spec(self, name: str) -> ArmSpec:
        return self._arm(name).spec

    def limits(self, name: str) -> np.ndarray:
        """Joint limits of arm ``name``, shape (n, 2), radians."""
        return self._arm(name).limits.copy()

    @property
    def arm_bodies(self) -> dict[str, int]:
        """pybullet body id of each arm in the world (e.g. to find it in a segmentation)."""
        return {name: arm.body for name, arm in self._arms.items()}

    @property
    def table_height(self) -> float:
        return self.table.table_height

    def objects(self) -> list[SimObject]:
        """Ground truth of the toys on the table (for evaluation, never for control)."""
        with self.lock:
            self._check_open()
            out = []
            for i, (toy, body) in enumerate(zip(self._toys, self._bodies, strict=True)):
                pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=self.client)
                yaw = p.getEulerFromQuaternion(orn)[2]
                out.append(SimObject(i, toy.class_name, np.array(pos),
                                     footprint_centre(toy.class_name, pos, yaw, toy.scale),
                                     float(yaw), toy.scale))
            return out

    # -- commands and motion -----------------------------------------------------------------
    def command(self, name: str, joints, speed: float | None = None) -> int:
        """Send arm ``name`` towards ``joints`` (n,); returns the command's id.

        Raises
        ------
        JointCommandError
            Wrong length, NaN/inf, outside the limits, or a speed that is not in
            ``(0, max_speed]``; the arm keeps doing what it did.
        """
        arm = self._arm(name)
        q = check_joints(joints, arm.limits)
        if speed is not None and not (is_real(speed) and
                                      0.0 < float(speed) <= arm.spec.max_speed):
            raise JointCommandError(f"speed must be in (0, {arm.spec.max_speed:g}] rad/s, "
                                    f"got {speed!r}", where="speed")
        with self._changed:
            self._check_open()
            arm.target = q
            arm.speed = float(speed) if speed is not None else arm.spec.max_speed
            arm.command += 1
            self._changed.notify_all()
            return arm.command

    def step(self, dt: float) -> None:
        """Advance the world by ``dt`` seconds (finite, >= 0): move the arms, step pybullet,
        notify. A NaN step made every joint NaN for good, a negative one drove the arms past
        their limits, so both are refused (:class:`SimArgumentError`)."""
        if not (is_real(dt) and 0.0 <= float(dt) < np.inf):
            raise SimArgumentError(f"a time step must be a finite number of seconds >= 0, "
                                   f"got {dt!r}")
        dt = float(dt)
        with self._changed:
            self._check_open()
            for arm in self._arms.values():
                if not np.array_equal(arm.joints, arm.target):
                    arm.joints = step_towards(arm.joints, arm.target, arm.speed, dt)
                    self._set(arm.body, arm.joints, self.client)
            p.setTimeStep(max(dt, 1e-4), physicsClientId=self.client)
            p.stepSimulation(physicsClientId=self.client)
            self.time += dt
            self._changed.notify_all()

    def settled(self, name: str) -> bool:
        arm = self._arm(name)
        with self.lock:
            self._check_open()
            return bool(np.array_equal(arm.joints, arm.target))

    def wait_settled(self, name: str, command: int, timeout: float) -> str:
        """Wait until arm ``name`` has reached the target of ``command``.

        Returns ``"settled"``, ``"preempted"`` (a newer command came first) or
        ``"timeout"``; a ``command`` never issued to the arm is a :class:`SimArgumentError`.
        """
        arm = self._arm(name)
        with self._changed:
            self._check_open()
            if not (is_real(command) and 1 <= command <= arm.command):
                raise SimArgumentError(f"arm {name!r} has had commands 1..{arm.command}, "
                                       f"not {command!r}")
            done = self._changed.wait_for(
                lambda: (self.closed or arm.command != command
                         or np.array_equal(arm.joints, arm.target)), timeout)
            self._check_open()
            if not done:
                return "timeout"
            return "settled" if arm.command == command else "preempted"

    def state(self, name: str) -> ArmState:
        arm = self._arm(name)
        with self.lock:
            self._check_open()
            pos, orn = self._tool(arm, arm.body, self.client)
            return ArmState(name, arm.joints.copy(), arm.target.copy(),
                            not np.array_equal(arm.joints, arm.target), arm.command, pos, orn,
                            self.time)

    def fk(self, name: str, joints) -> tuple[np.ndarray, np.ndarray]:
        """Where ``joints`` would put arm ``name``'s tool: position (3,), quaternion (4,).

        The arm in the world does not move. Raises :class:`JointCommandError` like
        :meth:`command`.
        """
        arm = self._arm(name)
        q = check_joints(joints, arm.limits)
        with self.lock:
            self._check_open()
            self._set(arm.shadow, q, self._shadow)
            return self._tool(arm, arm.shadow, self._shadow)

    # -- seeing ------------------------------------------------------------------------------
    def render(self, camera: CameraInfo, lighting: Lighting | None = None) -> Frame:
        """The world as ``camera`` sees it (arms included), labels of the toys."""
        with self.lock:
            self._check_open()
            return self.table.render(camera, lighting)

    def render_rgb(self, camera: CameraInfo, lighting: Lighting | None = None) -> np.ndarray:
        """Only the RGB frame (H, W, 3) uint8: no segmentation, no labels (faster)."""
        light = lighting or Lighting()
        with self.lock:
            self._check_open()
            _, _, rgba, _, _ = p.getCameraImage(
                camera.width, camera.height,
                viewMatrix=camera.view_matrix.T.ravel().tolist(),
                projectionMatrix=camera.projection_matrix.T.ravel().tolist(),
                shadow=0, renderer=p.ER_TINY_RENDERER, flags=p.ER_NO_SEGMENTATION_MASK,
                lightDirection=list(light.direction), lightColor=list(light.color),
                lightAmbientCoeff=light.ambient, lightDiffuseCoeff=light.diffuse,
                lightSpecularCoeff=light.specular, physicsClientId=self.client)
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(camera.height, camera.width, 4)
        return np.ascontiguousarray(rgb[..., :3])

    def close(self) -> None:
        """Disconnect pybullet (after any call in progress); closing twice is fine."""
        with self._changed:
            self.closed = True
            for attr in ("client", "_shadow"):
                client = getattr(self, attr, -1)
                if client is not None and client >= 0 and p.isConnected(client):
                    p.disconnect(physicsClientId=client)
                setattr(self, attr, -1)
            self._changed.notify_all()  # a wait_settled in progress ends

    def __enter__(self) -> SimWorld:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- helpers -----------------------------------------------------------------------------
    def _check_open(self) -> None:
        if self.closed:
            raise SimClosedError("the simulated world is closed")

    def _arm(self, name: str) -> _Arm:
        arm = self._arms.get(name)
        if arm is None:
            raise UnknownSimArmError(name, list(self._arms))
        return arm

    @staticmethod
    def _set(body: int, q: np.ndarray, client: int) -> None:
        for j, angle in enumerate(q):
            p.resetJointState(body, j, float(angle), physicsClientId=client)

    @staticmethod
    def _tool(arm: _Arm, body: int, client: int) -> tuple[np.ndarray, np.ndarray]:
        state = p.getLinkState(body, arm.spec.n_joints, computeForwardKinematics=True,
                               physicsClientId=client)
        return np.array(state[4]), np.array(state[5])
