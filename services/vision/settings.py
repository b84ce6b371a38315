"""Settings of the vision service, from the environment (``SENSORIMOTOR_VISION_*``) by a factory.

The camera geometry it trains for defaults to the arm simulator's table camera.
"""

from __future__ import annotations

from pydantic import DirectoryPath, Field, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from sensorimotor_services.common import check_camera_names

TRAINING_CODE = ("sensorimotor.vision.tabletop", "sensorimotor.vision.pipeline",
                 "sensorimotor.vision.features", "sensorimotor.vision.gabor",
                 "sensorimotor.vision.segmentation", "sensorimotor.llm.estimators",
                 "sensorimotor.scenes.layout", "sensorimotor.scenes.toys",
                 "sensorimotor.scenes.shapes", "sensorimotor.scenes.footprint",
                 "sensorimotor_services.vision.training")
"""Modules whose code shapes the trained vision (part of its cache key)."""


class VisionSettings(BaseSettings):
    """Everything the vision service can be told (environment prefix ``SENSORIMOTOR_VISION_``)."""

    model_config = SettingsConfigDict(env_prefix="SENSORIMOTOR_VISION_", frozen=True,
                                      allow_inf_nan=False)

    cameras: str = Field("table", description="comma-separated cameras to watch, or * for all")
    table_height: float = Field(0.625, description="z of the table plane (m)")
    model_dir: DirectoryPath | None = Field(None, description="load a trained tabletop vision "
                                            "from this existing folder (default: the cache, "
                                            "else train and cache)")
    train_views_per_class: int = Field(20, ge=2, le=500, description="training views per class")
    seed: int = Field(0, ge=0, description="seed of the training layouts")
    camera_width: int = Field(160, ge=16, le=1024)
    camera_height: int = Field(120, ge=16, le=1024)
    camera_fov_deg: float = Field(45.0, gt=1, lt=170)
    camera_distance: float = Field(0.45, gt=0.05, le=3.0)

    @field_validator("cameras")
    @classmethod
    def _camera_names(cls, cameras: str) -> str:
        return check_camera_names(cameras, every=True)

    def recipe(self) -> dict:
        """What shapes the trained model (its cache key): these settings and the code."""
        from sensorimotor_services.trained import code_digest

        return {**self.model_dump(include={"train_views_per_class", "seed", "camera_width",
                                           "camera_height", "camera_fov_deg",
                                           "camera_distance"}),
                "code": code_digest(*TRAINING_CODE)}


def load_settings(**overrides) -> VisionSettings:
    """The settings from the environment, with explicit ``overrides`` (None values ignored)."""
    return VisionSettings(**{k: v for k, v in overrides.items() if v is not None})
