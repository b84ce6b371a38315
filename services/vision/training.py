"""Training the vision service's tabletop vision: rendered table views of every toy class.

Views are seeded layouts of five toys spread over the table camera's field of view
(whole toys only), rendered with the camera geometry of the settings, which defaults
to the arm simulator's table camera; the classifier and the per-class heights learn
from them (:class:`~sensorimotor.vision.tabletop.TabletopVision`).
"""

from __future__ import annotations

import numpy as np

from sensorimotor.scenes.layout import Region, balanced_layouts, render_layouts
from sensorimotor.vision.tabletop import TabletopVision
from sensorimotor_services.vision.settings import VisionSettings

TABLE_CENTRE = (0.5, 0.0)


def training_region(settings: VisionSettings) -> Region:
    """The part of the table the camera sees, 3.5 cm in from every edge of its view."""
    half_v = settings.camera_distance * np.tan(np.radians(settings.camera_fov_deg) / 2)
    half_u = half_v * settings.camera_width / settings.camera_height
    return Region(TABLE_CENTRE, (max(half_v - 0.035, 0.05), max(half_u - 0.035, 0.05)))


def train(settings: VisionSettings) -> TabletopVision:
    """A tabletop vision trained on ``train_views_per_class`` views of every class."""
    s = settings
    rng = np.random.default_rng(s.seed)
    layouts = balanced_layouts(rng, s.train_views_per_class, training_region(s))
    frames = render_layouts(layouts, lambda table: table.overhead_camera(
        s.camera_width, s.camera_height, s.camera_fov_deg, s.camera_distance))
    return TabletopVision().fit(frames)
