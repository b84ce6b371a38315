"""Seeded layouts of toys on the table, and frames rendered from them.

A layout is a list of :class:`Placement` (class, position on the table, yaw, scale)
whose footprint circles keep a gap; it is a pure function of the generator it is drawn
with. :func:`render_layouts` puts each layout on a fresh :class:`TableScene` and renders
it, keeping only frames where every toy is seen whole (off the image border), so that
training views and test scenes of the table camera come from one place.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np
import pybullet as p

from sensorimotor.checks import as_generator, is_integer, is_real
from sensorimotor.scenes.camera import CameraInfo, Lighting
from sensorimotor.scenes.errors import PlacementFailedError, SceneConfigError
from sensorimotor.scenes.shapes import CLASSES, footprint_radius
from sensorimotor.scenes.toys import Frame, TableScene, class_id


@dataclass(frozen=True)
class Placement:
    """One toy on the table: its class, body origin (x, y) in m, yaw (rad) and scale."""

    class_name: str
    x: float
    y: float
    yaw: float
    scale: float = 1.0


@dataclass(frozen=True)
class Region:
    """An axis-aligned rectangle on the table: centre (x, y) and half extents (m)."""

    centre: tuple[float, float]
    half_extent: tuple[float, float]

    def __post_init__(self) -> None:
        if min(self.half_extent) <= 0:
            raise SceneConfigError(f"half extents must be positive, got {self.half_extent}")


def random_layout(rng: np.random.Generator | int | None, class_names: Sequence[str], region: Region,
                  scale: tuple[float, float] = (0.9, 1.1), gap: float = 0.015,
                  max_tries: int = 500) -> list[Placement]:
    """Place one toy of each of ``class_names`` inside ``region``, footprints ``gap`` apart.

    Each toy's footprint circle (:func:`~sensorimotor.scenes.shapes.footprint_radius`)
    lies inside the region; positions are drawn uniformly until none overlaps.

    Raises
    ------
    PlacementFailedError
        No arrangement was found in ``max_tries`` draws (too many toys for the region).
    """
    rng = as_generator(rng, SceneConfigError, "rng")
    if isinstance(class_names, str):
        raise SceneConfigError(f"class_names must be a list of names, got the string "
                               f"{class_names!r}")
    if not (is_real(gap) and gap >= 0 and is_integer(max_tries) and max_tries >= 1):
        raise SceneConfigError(f"need gap >= 0 and max_tries >= 1, got {gap!r}, {max_tries!r}")
    toys = [CLASSES[class_id(name)] for name in class_names]
    scales = rng.uniform(*scale, len(toys))
    yaws = rng.uniform(0.0, 2.0 * np.pi, len(toys))
    radii = np.array([footprint_radius(t, s) for t, s in zip(toys, scales, strict=True)])
    centre, half = np.asarray(region.centre, float), np.asarray(region.half_extent, float)
    if np.any(radii[:, None] >= half[None, :]):
        raise PlacementFailedError(f"a toy is larger than the region {region}")
    for _ in range(max_tries):
        xy = centre + rng.uniform(-1.0, 1.0, (len(toys), 2)) * (half - radii[:, None])
        d = np.linalg.norm(xy[:, None] - xy[None], axis=2) + np.eye(len(toys)) * 1e9
        if np.all(d >= radii[:, None] + radii[None, :] + gap):
            return [Placement(t.name, float(x), float(y), float(a), float(s))
                    for t, (x, y), a, s in zip(toys, xy, yaws, scales, strict=True)]
    raise PlacementFailedError(f"no arrangement of {len(toys)} toys {gap} m apart in {region} "
                               f"after {max_tries} draws; use fewer toys or a larger region")


def balanced_layouts(rng: np.random.Generator | int | None, views_per_class: int, region: Region,
                     per_layout: int = 5, class_names: Sequence[str] | None = None,
                     **kwargs) -> list[list[Placement]]:
    """Layouts holding ``views_per_class`` toys of every class, dealt ``per_layout`` at a
    time in a random order (``kwargs`` go to :func:`random_layout`)."""
    rng = as_generator(rng, SceneConfigError, "rng")
    names = list(class_names or [c.name for c in CLASSES])
    deck = np.repeat(np.arange(len(names)), views_per_class)
    rng.shuffle(deck)
    return [random_layout(rng, [names[k] for k in deck[i:i + per_layout]], region, **kwargs)
            for i in range(0, len(deck), per_layout)]


def place(table: TableScene, layout: Iterable[Placement], mass: float = 0.0) -> list[int]:
    """Add the toys of ``layout`` to ``table`` (static bodies by default); their body ids."""
    return [table.add_toy(t.class_name, (t.x, t.y), t.yaw, t.scale, mass=mass) for t in layout]


def whole_in_view(frame: Frame, margin: int = 2) -> bool:
    """Every labelled toy is seen, with its mask at least ``margin`` px off the border."""
    h, w = frame.segmentation.shape
    for label in frame.objects:
        x0, y0, x1, y1 = label.bbox
        if x0 < margin or y0 < margin or x1 > w - 1 - margin or y1 > h - 1 - margin:
            return False
    return True


def render_layouts(layouts: Iterable[Sequence[Placement]],
                   camera: CameraInfo | Callable[[TableScene], CameraInfo],
                   lighting: Lighting | None = None, table_position=(0.5, 0.0),
                   margin: int = 2) -> Iterator[Frame]:
    """Render each layout on a fresh table; frames where a toy is cut off are skipped.

    ``camera`` is a camera, or a function of the table returning one (e.g.
    ``lambda t: t.overhead_camera()``). The frames' labels carry each toy's pose.
    """
    client = p.connect(p.DIRECT)
    try:
        for layout in layouts:
            p.resetSimulation(physicsClientId=client)
            table = TableScene(client=client, table_position=table_position)
            place(table, layout)
            cam = camera(table) if callable(camera) else camera
            frame = table.render(cam, lighting)
            if whole_in_view(frame, margin):
                yield frame
    finally:
        p.disconnect(physicsClientId=client)
