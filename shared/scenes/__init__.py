"""Rendered scenes: seeded toy-piece scenes with exact labels, and a table scene.

Everything renders with pybullet in DIRECT mode (TinyRenderer, no shadows); no downloads.
"""

from sensorimotor.scenes.camera import CameraInfo, Lighting, make_camera, render
from sensorimotor.scenes.errors import (
    PlacementFailedError,
    SceneConfigError,
    SceneError,
    UnknownClassError,
)
from sensorimotor.scenes.shapes import CLASS_NAMES, CLASSES, ToyClass
from sensorimotor.scenes.toys import (
    Frame,
    ObjectLabel,
    SceneConfig,
    TableScene,
    ToySceneGenerator,
    class_id,
)

__all__ = [
    "CLASSES",
    "CLASS_NAMES",
    "CameraInfo",
    "Frame",
    "Lighting",
    "ObjectLabel",
    "PlacementFailedError",
    "SceneConfig",
    "SceneConfigError",
    "SceneError",
    "TableScene",
    "ToyClass",
    "ToySceneGenerator",
    "UnknownClassError",
    "class_id",
    "make_camera",
    "render",
]
