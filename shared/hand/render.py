"""Rendering the hand with pybullet (DIRECT, TinyRenderer) to monochrome images.

The hand is one pybullet multibody built from primitives: the base carries the palm
(a box) and the forearm (a capsule); each finger is a chain of four revolute joints
(abduction, then three flexions) whose three phalanges are capsules. Rendering runs on
a private DIRECT connection with ``shadow=0`` (faster, same image). The background is
set to black from the segmentation mask (pybullet leaves it white).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pybullet as pb
from tqdm import tqdm

from sensorimotor.hand.camera import Camera
from sensorimotor.hand.errors import ParameterValueError, RendererClosedError
from sensorimotor.hand.geometry import HandGeometry
from sensorimotor.hand.postures import full_params, joint_angles
from sensorimotor.hand.projection import fingertips

_GRAY = [0.85, 0.85, 0.85, 1.0]
_Y_FROM_Z = [-np.sqrt(0.5), 0.0, 0.0, np.sqrt(0.5)]  # quaternion turning a capsule's z into y


@dataclass(frozen=True)
class Lighting:
    """TinyRenderer lighting: a directional light (direction towards the light)."""

    direction: tuple[float, float, float] = (0.4, 0.6, 1.0)
    ambient: float = 0.35
    diffuse: float = 0.65
    specular: float = 0.05


def _hand_quaternion(roll: float, pitch: float) -> list[float]:
    """Quaternion (x, y, z, w) of :func:`~sensorimotor.hand.kinematics.hand_rotation`."""
    cx, sx = np.cos(pitch / 2), np.sin(pitch / 2)
    cy, sy = np.cos(roll / 2), np.sin(roll / 2)
    return [sx * cy, cx * sy, sx * sy, cx * cy]


def _axis_quaternion(axis: int, angle: float) -> list[float]:
    q = [0.0, 0.0, 0.0, np.cos(angle / 2)]
    q[axis] = np.sin(angle / 2)
    return q


def _capsule(client: int, radius: float, length: float) -> int:
    """A capsule from the link origin along its ``+y`` for ``length`` (cap centres at the ends)."""
    return pb.createVisualShape(pb.GEOM_CAPSULE, radius=radius, length=length, rgbaColor=_GRAY,
                                visualFramePosition=[0.0, length / 2, 0.0],
                                visualFrameOrientation=_Y_FROM_Z, physicsClientId=client)


def build_hand(client: int, geometry: HandGeometry) -> int:
    """Create the hand multibody on pybullet connection ``client``; return its body id.

    Link ``4 f + k`` is joint ``k`` of finger ``f`` (thumb first); links ``4 f + 1..3``
    carry the phalanges, link ``4 f`` is the massless abduction link.
    """
    wrist_y = -geometry.palm_half_extents[1]
    arm = geometry.forearm_length
    base = pb.createVisualShapeArray(
        shapeTypes=[pb.GEOM_BOX, pb.GEOM_CAPSULE],
        halfExtents=[list(geometry.palm_half_extents), [0, 0, 0]],
        radii=[0.0, geometry.forearm_radius], lengths=[0.0, arm],
        rgbaColors=[_GRAY, _GRAY],
        visualFramePositions=[[0, 0, 0], [0, wrist_y - arm / 2, 0]],
        visualFrameOrientations=[[0, 0, 0, 1], _Y_FROM_Z], physicsClientId=client)
    visuals, positions, orientations, parents, axes = [], [], [], [], []
    for finger in geometry.fingers:
        first = len(visuals) + 1  # parent index of the abduction link's children (1-based)
        visuals += [-1] + [_capsule(client, finger.radius, length) for length in finger.lengths]
        positions += [list(finger.base), [0, 0, 0], [0, finger.lengths[0], 0],
                      [0, finger.lengths[1], 0]]
        orientations += [_axis_quaternion(2, finger.yaw), [0, 0, 0, 1],
                         _axis_quaternion(1, finger.twist), [0, 0, 0, 1]]
        parents += [0, first, first + 1, first + 2]
        axes += [[0, 0, 1], [1, 0, 0], [1, 0, 0], [1, 0, 0]]
    n = len(visuals)
    return pb.createMultiBody(
        baseMass=0, baseCollisionShapeIndex=-1, baseVisualShapeIndex=base,
        linkMasses=[0.01] * n, linkCollisionShapeIndices=[-1] * n, linkVisualShapeIndices=visuals,
        linkPositions=positions, linkOrientations=orientations,
        linkInertialFramePositions=[[0, 0, 0]] * n,
        linkInertialFrameOrientations=[[0, 0, 0, 1]] * n,
        linkParentIndices=parents, linkJointTypes=[pb.JOINT_REVOLUTE] * n, linkJointAxis=axes,
        physicsClientId=client)


@dataclass
class RenderedBatch:
    """Images with exact labels.

    Attributes
    ----------
    images : uint8 array, shape (n, height, width), monochrome, black background.
    tips : array, shape (n, 5, 2), fingertip pixel positions (x, y), thumb first.
    visible : bool array, shape (n, 5), the fingertip is inside the image and its own
        distal phalanx is what the camera sees at its pixel.
    params : array, shape (n, 8), the parameters rendered.
    """

    images: np.ndarray
    tips: np.ndarray
    visible: np.ndarray
    params: np.ndarray


class HandRenderer:
    """Renders hand images on a private pybullet DIRECT connection.

    Parameters
    ----------
    camera : Camera (default 80 x 80).
    geometry : HandGeometry.
    supersample : render ``s`` times larger and average ``s x s`` blocks (anti-aliasing).
    lighting : Lighting.

    Use as a context manager or call :meth:`close`.
    """

    def __init__(self, camera: Camera | None = None, geometry: HandGeometry | None = None,
                 supersample: int = 1, lighting: Lighting | None = None) -> None:
        if int(supersample) != supersample or supersample < 1:
            raise ParameterValueError(f"supersample must be an integer >= 1, got {supersample!r}")
        self.camera = camera or Camera()
        self.geometry = geometry or HandGeometry()
        self.supersample = int(supersample)
        self.lighting = lighting or Lighting()
        self._client: int | None = pb.connect(pb.DIRECT)
        self.body = build_hand(self._client, self.geometry)
        self._view = self.camera.view_matrix().T.ravel().tolist()
        n_links = pb.getNumJoints(self.body, physicsClientId=self._client)
        self._joints = list(range(n_links))
        self._distal_links = np.arange(4 * len(self.geometry.fingers)).reshape(-1, 4)[:, 3]

    def close(self) -> None:
        """Disconnect from pybullet (idempotent)."""
        if self._client is not None:
            pb.disconnect(physicsClientId=self._client)
            self._client = None

    def __enter__(self) -> HandRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def client(self) -> int:
        if self._client is None:
            raise RendererClosedError("the renderer is closed; make a new HandRenderer")
        return self._client

    def set_pose(self, params: np.ndarray) -> None:
        """Put the multibody into the posture ``params`` (5 | 8,) (placement is the camera's)."""
        params = full_params(params, self.camera, ndim=1)
        angles = joint_angles(params[:3]).ravel()
        client = self.client
        quat = _hand_quaternion(params[3], params[4])
        pb.resetBasePositionAndOrientation(self.body, [0, 0, 0], quat, physicsClientId=client)
        for joint, angle in zip(self._joints, angles, strict=True):
            pb.resetJointState(self.body, joint, float(angle), physicsClientId=client)

    def render_raw(self, params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The supersampled grey image (float, 0..1) and segmentation mask, (sH, sW) each."""
        params = full_params(params, self.camera, ndim=1)
        self.set_pose(params)
        s, cam, light = self.supersample, self.camera, self.lighting
        proj = cam.projection_matrix(*params[5:8]).T.ravel().tolist()
        _, _, rgb, _, seg = pb.getCameraImage(
            cam.width * s, cam.height * s, self._view, proj, shadow=0,
            lightDirection=list(light.direction), lightAmbientCoeff=light.ambient,
            lightDiffuseCoeff=light.diffuse, lightSpecularCoeff=light.specular,
            renderer=pb.ER_TINY_RENDERER,
            flags=pb.ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX, physicsClientId=self.client)
        rgb = np.asarray(rgb, dtype=np.uint8).reshape(cam.height * s, cam.width * s, 4)
        seg = np.asarray(seg).reshape(cam.height * s, cam.width * s)
        gray = np.where(seg >= 0, rgb[..., 0], 0).astype(np.float32) / 255.0
        return gray, seg

    def render(self, params: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Render one hand.

        Returns
        -------
        image : uint8 array, shape (height, width).
        tips : array, shape (5, 2), fingertip pixels (x, y).
        visible : bool array, shape (5,).
        """
        batch = self.render_batch(full_params(params, self.camera, ndim=1)[None])
        return batch.images[0], batch.tips[0], batch.visible[0]

    def render_batch(self, params: np.ndarray, progress: bool = False) -> RenderedBatch:
        """Render every row of ``params`` (n, 5 | 8) into a :class:`RenderedBatch`.

        ``params`` must pass :func:`~sensorimotor.hand.postures.full_params` with this
        renderer's camera (:class:`ParameterShapeError` / :class:`ParameterValueError`).
        """
        params = np.atleast_2d(full_params(params, self.camera, ndim=(1, 2)))
        cam, s = self.camera, self.supersample
        n = params.shape[0]
        tips = fingertips(params, self.geometry, cam, supersample=s)
        tips_hi = (tips + 0.5) * s - 0.5  # the same points in the supersampled render
        images = np.empty((n, cam.height, cam.width), dtype=np.uint8)
        visible = np.empty((n, 5), dtype=bool)
        for i in tqdm(range(n), disable=not progress, desc="render hands", leave=False):
            gray, seg = self.render_raw(params[i])
            if s > 1:
                gray = gray.reshape(cam.height, s, cam.width, s).mean(axis=(1, 3))
            images[i] = np.clip(np.rint(gray * 255.0), 0, 255).astype(np.uint8)
            visible[i] = self._visibility(seg, tips_hi[i])
        return RenderedBatch(images, tips, visible, params)

    def _visibility(self, seg: np.ndarray, tips_hi: np.ndarray) -> np.ndarray:
        """Whether each fingertip's own distal phalanx is seen at its (supersampled) pixel."""
        cols, rows = np.rint(tips_hi[:, 0]).astype(int), np.rint(tips_hi[:, 1]).astype(int)
        h, w = seg.shape
        inside = (cols >= 0) & (cols < w) & (rows >= 0) & (rows < h)
        values = seg[np.clip(rows, 0, h - 1), np.clip(cols, 0, w - 1)]
        own = values == self.body + ((self._distal_links + 1) << 24)
        return inside & own
