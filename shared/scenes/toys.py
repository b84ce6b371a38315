"""Seeded scenes of toy pieces rendered with pybullet (DIRECT mode, TinyRenderer, no shadows).

:class:`ToySceneGenerator` draws scene ``index`` as a pure function of ``(seed, index)``:
up to five non-overlapping objects from :data:`~sensorimotor.scenes.shapes.CLASSES` on a
dark background, each with a random yaw, scale and position, seen by a camera of random
azimuth and elevation ("tilt") under random lighting.  Each :class:`Frame` carries exact
labels (class, pixel mask, mask centroid, pose) and the camera (intrinsics and pose).

:class:`TableScene` puts the same toys on a table in a physics scene for the arm
simulator and renders it from any camera.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np
import pybullet as p
import pybullet_data

from sensorimotor.checks import as_generator, is_integer, is_real
from sensorimotor.scenes.camera import CameraInfo, Lighting, make_camera, render
from sensorimotor.scenes.errors import PlacementFailedError, SceneConfigError, UnknownClassError
from sensorimotor.scenes.shapes import CLASS_NAMES, CLASSES, ToyClass, create_toy, footprint_radius


@dataclass(frozen=True)
class SceneConfig:
    """Ranges of the random scene parameters (angles in degrees, lengths in metres)."""

    width: int = 160
    height: int = 120
    fov_deg: float = 45.0
    camera_distance: float = 0.36
    elevation_deg: tuple[float, float] = (60.0, 90.0)  # 90 = looking straight down
    n_objects: tuple[int, int] = (3, 5)
    scale: tuple[float, float] = (0.85, 1.15)
    background: int = 10  # grey level of the dark background
    noise_std: float = 1.5  # sensor noise, grey levels
    min_gap_px: int = 3  # free pixels between two objects' masks
    min_area_px: int = 30
    max_tries: int = 150

    def validate(self) -> None:
        if not (is_integer(self.width) and is_integer(self.height)
                and self.width >= 1 and self.height >= 1):
            raise SceneConfigError(f"width and height must be integers >= 1, got "
                                   f"{self.width!r}, {self.height!r}")
        if not (is_real(self.camera_distance) and self.camera_distance > 0):
            raise SceneConfigError(f"camera_distance must be > 0 m, got "
                                   f"{self.camera_distance!r}")
        if not (is_real(self.noise_std) and 0 <= self.noise_std < math.inf):
            raise SceneConfigError(f"noise_std must be >= 0 grey levels, got {self.noise_std!r}")
        if not (is_integer(self.background) and 0 <= self.background <= 255):
            raise SceneConfigError(f"background must be a grey level 0..255, got "
                                   f"{self.background!r}")
        for name in ("min_gap_px", "min_area_px", "max_tries"):
            value, least = getattr(self, name), 0 if name == "min_gap_px" else 1
            if not (is_integer(value) and value >= least):
                raise SceneConfigError(f"{name} must be an integer >= {least}, got {value!r}")
        lo, hi = self.n_objects
        if not (1 <= lo <= hi <= 5):
            raise SceneConfigError(f"need 1 <= lo <= hi <= 5 objects, got {self.n_objects}")
        if not (0.0 < self.elevation_deg[0] <= self.elevation_deg[1] <= 90.0):
            raise SceneConfigError("elevation_deg must lie in (0, 90] with lo <= hi")
        if not (0.0 < self.scale[0] <= self.scale[1]):
            raise SceneConfigError("scale range must be positive with lo <= hi")


@dataclass
class ObjectLabel:
    """The exact label of one object in a frame.

    mask : shape (H, W) bool; centroid : shape (2,) (x, y) mask centroid in pixels;
    bbox : (x0, y0, x1, y1) inclusive pixel bounds; position : shape (3,) world (m).
    """

    class_name: str
    class_id: int
    mask: np.ndarray = field(repr=False)
    centroid: np.ndarray
    bbox: tuple[int, int, int, int]
    position: np.ndarray
    yaw: float
    scale: float
    body_id: int = -1


@dataclass
class Frame:
    """One rendered frame.

    rgb : shape (H, W, 3) uint8; segmentation : shape (H, W) int, the index into
    ``objects`` of the object seen at each pixel, -1 for background.
    """

    rgb: np.ndarray = field(repr=False)
    segmentation: np.ndarray = field(repr=False)
    objects: list[ObjectLabel]
    camera: CameraInfo = field(repr=False)
    lighting: Lighting
    index: int = -1

    @property
    def grey(self) -> np.ndarray:
        """Shape (H, W) uint8, the luminance of ``rgb``."""
        return cv2.cvtColor(self.rgb, cv2.COLOR_RGB2GRAY)


def class_id(name: str) -> int:
    """Index of a class name in :data:`CLASS_NAMES`."""
    try:
        return CLASS_NAMES.index(name)
    except ValueError:
        raise UnknownClassError(f"unknown toy class {name!r}; known: {CLASS_NAMES}") from None


def _labels(seg: np.ndarray, bodies: Sequence[int], toys: Sequence[ToyClass],
            poses: Sequence[tuple[np.ndarray, float, float]]) -> tuple[np.ndarray, list]:
    """Per-object masks and labels from a body-id segmentation."""
    index_seg = np.full(seg.shape, -1, dtype=np.int64)
    labels = []
    for i, (body, toy, (pos, yaw, scale)) in enumerate(zip(bodies, toys, poses, strict=True)):
        mask = seg == body
        index_seg[mask] = i
        ys, xs = np.nonzero(mask)
        centroid = np.array([xs.mean(), ys.mean()]) if len(xs) else np.array([np.nan, np.nan])
        bbox = ((int(xs.min()), int(ys.min()), int(xs.max()), int(ys.max())) if len(xs)
                else (-1, -1, -1, -1))
        labels.append(ObjectLabel(toy.name, class_id(toy.name), mask, centroid, bbox,
                                  np.asarray(pos, float), float(yaw), float(scale), body))
    return index_seg, labels


def _separated(labels: list[ObjectLabel], shape: tuple[int, int], cfg: SceneConfig) -> bool:
    """All masks big enough, off the image border and at least ``min_gap_px`` apart."""
    h, w = shape
    m = cfg.min_gap_px
    kernel = np.ones((2 * m + 1, 2 * m + 1), np.uint8)
    grown = np.zeros(shape, np.int32)
    for lab in labels:
        if lab.mask.sum() < cfg.min_area_px:
            return False
        x0, y0, x1, y1 = lab.bbox
        if x0 < m or y0 < m or x1 > w - 1 - m or y1 > h - 1 - m:
            return False
        grown += cv2.dilate(lab.mask.astype(np.uint8), kernel).astype(np.int32)
    return bool(grown.max() <= 1)


class ToySceneGenerator:
    """Seeded generator of toy scenes.

    Parameters
    ----------
    config : :class:`SceneConfig`.
    seed : scene ``i`` is drawn from ``numpy.random.default_rng([seed, i])``, so any scene
        can be regenerated alone, in any order. An integer >= 0; a numpy Generator or
        None (fresh entropy) stands for the integer drawn from it once, here
        (:attr:`seed` then says which, so the scenes can be made again).
    classes : the toy classes to draw from (default all of :data:`CLASSES`).

    Use as a context manager or call :meth:`close` to release the pybullet client.
    """

    def __init__(self, config: SceneConfig | None = None,
                 seed: int | np.random.Generator | None = 0,
                 classes: Sequence[ToyClass] = CLASSES) -> None:
        self.config = config or SceneConfig()
        self.config.validate()
        if not is_integer(seed):  # scene i is drawn from default_rng([seed, i]): an integer
            seed = as_generator(seed, SceneConfigError, "seed").integers(2**63)
        elif seed < 0:
            raise SceneConfigError(f"seed must be None, an integer >= 0 or a numpy Generator, "
                                   f"got {seed!r}")
        self.seed = int(seed)
        self.classes = tuple(classes)
        if not self.classes:
            raise SceneConfigError(f"classes must hold at least one of {list(CLASS_NAMES)}")
        unknown = [getattr(c, "name", c) for c in self.classes if c not in CLASSES]
        if unknown:  # create_toy builds only the built-in shapes
            raise SceneConfigError(f"unknown toy classes {unknown}: the renderer draws only "
                                   f"{list(CLASS_NAMES)}")
        self._client = p.connect(p.DIRECT)

    def close(self) -> None:
        if self._client >= 0:
            p.disconnect(physicsClientId=self._client)
            self._client = -1

    def __enter__(self) -> ToySceneGenerator:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def class_names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.classes)

    def _camera(self, rng: np.random.Generator) -> CameraInfo:
        cfg = self.config
        el = math.radians(rng.uniform(*cfg.elevation_deg))
        az = rng.uniform(0.0, 2.0 * math.pi)
        d = cfg.camera_distance
        eye = [d * math.cos(el) * math.cos(az), d * math.cos(el) * math.sin(az), d * math.sin(el)]
        up = [-math.cos(az), -math.sin(az), 0.0]  # image top = far side, defined at el = 90
        return make_camera(eye, [0.0, 0.0, 0.0], up, cfg.width, cfg.height, cfg.fov_deg)

    @staticmethod
    def _lighting(rng: np.random.Generator) -> Lighting:
        az = rng.uniform(0.0, 2.0 * math.pi)
        el = math.radians(rng.uniform(35.0, 90.0))
        direction = (math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el))
        return Lighting(direction=direction, color=tuple(rng.uniform(0.85, 1.0, 3)),
                        ambient=float(rng.uniform(0.45, 0.75)),
                        diffuse=float(rng.uniform(0.3, 0.65)),
                        specular=float(rng.uniform(0.0, 0.3)))

    def _positions(self, rng, camera: CameraInfo, radii: np.ndarray) -> np.ndarray:
        """Ground positions (n, 2) with bounding circles apart, inside the view."""
        cfg = self.config
        half_v = cfg.camera_distance * math.tan(math.radians(cfg.fov_deg) / 2.0) * 0.8
        half_u = half_v * cfg.width / cfg.height
        fwd = -camera.up[:2]  # ground direction of the image's upward axis, negated
        right = np.array([-fwd[1], fwd[0]])
        pts = np.zeros((len(radii), 2))
        for _ in range(500):
            for i, r in enumerate(radii):
                uv = rng.uniform([-half_u + r, -half_v + r], [half_u - r, half_v - r])
                pts[i] = uv[0] * right + uv[1] * fwd
            d = np.linalg.norm(pts[:, None] - pts[None], axis=2) + np.eye(len(radii)) * 1e9
            if np.all(d >= radii[:, None] + radii[None, :] + 0.006):
                return pts
        return pts

    def scene(self, index: int, class_names: Sequence[str] | None = None) -> Frame:
        """Render scene ``index``; ``class_names`` fixes the objects (default: random)."""
        cfg = self.config
        if not (is_integer(index) and index >= 0):  # 1.7 was scene 1, -1 numpy's error
            raise SceneConfigError(f"a scene index must be an integer >= 0, got {index!r}")
        if isinstance(class_names, str):  # "duck" was split into letters
            raise SceneConfigError(f"class_names must be a list of names, got the string "
                                   f"{class_names!r}")
        rng = np.random.default_rng([self.seed, int(index)])
        if class_names is None:
            n = int(rng.integers(cfg.n_objects[0], cfg.n_objects[1] + 1))
            toys = [self.classes[k] for k in rng.integers(0, len(self.classes), n)]
        else:
            lookup = {c.name: c for c in self.classes}
            if not 1 <= len(class_names) <= 5:
                raise SceneConfigError(f"a scene holds 1 to 5 objects, got {len(class_names)}")
            try:
                toys = [lookup[name] for name in class_names]
            except KeyError as exc:
                raise UnknownClassError(f"unknown toy class {exc.args[0]!r}") from None
        camera = self._camera(rng)
        lighting = self._lighting(rng)
        scales = rng.uniform(*cfg.scale, len(toys))
        yaws = rng.uniform(0.0, 2.0 * math.pi, len(toys))
        radii = np.array([footprint_radius(t, s) for t, s in zip(toys, scales, strict=True)])
        p.resetSimulation(physicsClientId=self._client)
        bodies = [create_toy(t, (0.0, 0.0, 0.0), yaw, s, self._client)
                  for t, yaw, s in zip(toys, yaws, scales, strict=True)]
        orns = [p.getQuaternionFromEuler((0.0, 0.0, yaw)) for yaw in yaws]
        for _ in range(cfg.max_tries):  # move the bodies until their masks are apart
            xy = self._positions(rng, camera, radii)
            for body, (x, y), orn in zip(bodies, xy, orns, strict=True):
                p.resetBasePositionAndOrientation(body, (x, y, 0.0), orn,
                                                  physicsClientId=self._client)
            rgb, seg = render(camera, lighting, self._client)
            poses = [((x, y, 0.0), yaw, s) for (x, y), yaw, s in zip(xy, yaws, scales, strict=True)]
            index_seg, labels = _labels(seg, bodies, toys, poses)
            if _separated(labels, seg.shape, cfg):
                rgb = self._finish(rgb, index_seg, rng)
                return Frame(rgb, index_seg, labels, camera, lighting, int(index))
        raise PlacementFailedError(
            f"scene {index}: no separated arrangement of {len(toys)} objects in "
            f"{cfg.max_tries} tries; use fewer objects or a larger camera_distance")

    def _finish(self, rgb: np.ndarray, index_seg: np.ndarray, rng) -> np.ndarray:
        """Dark background and sensor noise."""
        img = rgb.astype(np.float32)
        img[index_seg < 0] = float(self.config.background)
        img += rng.normal(0.0, self.config.noise_std, img.shape).astype(np.float32)
        return np.clip(np.rint(img), 0, 255).astype(np.uint8)

    def scenes(self, n: int, start: int = 0) -> Iterator[Frame]:
        """Scenes ``start .. start + n - 1``."""
        for i in range(start, start + n):
            yield self.scene(i)

    def balanced_scenes(self, views_per_class: int, start: int = 0,
                        per_scene: int | None = None) -> Iterator[Frame]:
        """Scenes holding exactly ``views_per_class`` objects of every class.

        The classes are dealt out in a seeded random order, ``per_scene`` objects per
        scene (default the largest of ``config.n_objects``).
        """
        k = per_scene or self.config.n_objects[1]
        rng = np.random.default_rng([self.seed, int(start), 7919])
        deck = np.repeat(np.arange(len(self.classes)), views_per_class)
        rng.shuffle(deck)
        for j, first in enumerate(range(0, len(deck), k)):
            names = [self.classes[c].name for c in deck[first:first + k]]
            yield self.scene(start + j, names)


class TableScene:
    """Toys on a table in a physics scene, rendered from any camera.

    Parameters
    ----------
    client : an existing pybullet client id (e.g. the arm simulator's), or None to
        connect a private DIRECT client (closed by :meth:`close`).
    table_position : (x, y) of the table centre on the floor.
    dark_table : paint the table top dark (figure-ground by intensity then works).

    Attributes
    ----------
    table_height : z of the table top (m).
    """

    TABLE_TOP = 0.625  # pybullet_data table.urdf: top box 0.05 thick centred at 0.6

    def __init__(self, client: int | None = None, table_position=(0.5, 0.0),
                 dark_table: bool = True) -> None:
        self._own = client is None
        self.client = p.connect(p.DIRECT) if client is None else int(client)
        data = pybullet_data.getDataPath()
        self.plane_id = p.loadURDF(f"{data}/plane.urdf", physicsClientId=self.client)
        self.table_id = p.loadURDF(f"{data}/table/table.urdf",
                                   basePosition=[table_position[0], table_position[1], 0.0],
                                   useFixedBase=True, physicsClientId=self.client)
        if dark_table:
            p.changeVisualShape(self.table_id, -1, rgbaColor=[0.08, 0.08, 0.08, 1],
                                textureUniqueId=-1, physicsClientId=self.client)
        self.table_center = np.array([table_position[0], table_position[1], self.TABLE_TOP])
        self.table_height = self.TABLE_TOP
        self._toys: list[tuple[int, ToyClass, np.ndarray, float, float]] = []

    def add_toy(self, class_name: str, xy, yaw: float = 0.0, scale: float = 1.0,
                mass: float = 0.05) -> int:
        """Put a toy on the table top at world (x, y); returns its body id."""
        toy = CLASSES[class_id(class_name)]
        pos = np.array([xy[0], xy[1], self.table_height])
        body = create_toy(toy, pos, yaw, scale, self.client, with_collision=True, mass=mass)
        self._toys.append((body, toy, pos, float(yaw), float(scale)))
        return body

    def overhead_camera(self, width: int = 160, height: int = 120, fov_deg: float = 45.0,
                        distance: float = 0.45, elevation_deg: float = 90.0,
                        azimuth_deg: float = 180.0) -> CameraInfo:
        """A camera aimed at the table centre from ``distance`` (m)."""
        el, az = math.radians(elevation_deg), math.radians(azimuth_deg)
        c = self.table_center
        eye = c + distance * np.array([math.cos(el) * math.cos(az),
                                       math.cos(el) * math.sin(az), math.sin(el)])
        up = [-math.cos(az), -math.sin(az), 0.0]
        return make_camera(eye, c, up, width, height, fov_deg)

    def render(self, camera: CameraInfo, lighting: Lighting | None = None) -> Frame:
        """Render the scene; labels for the toys added with :meth:`add_toy` (current poses)."""
        lighting = lighting or Lighting()
        rgb, seg = render(camera, lighting, self.client)
        bodies, toys, poses = [], [], []
        for body, toy, _, _, scale in self._toys:
            pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=self.client)
            yaw = p.getEulerFromQuaternion(orn)[2]
            bodies.append(body)
            toys.append(toy)
            poses.append((np.asarray(pos), yaw, scale))
        index_seg, labels = _labels(seg, bodies, toys, poses)
        return Frame(rgb, index_seg, labels, camera, lighting)

    def close(self) -> None:
        if self._own and self.client >= 0:
            p.disconnect(physicsClientId=self.client)
            self.client = -1

    def __enter__(self) -> TableScene:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
