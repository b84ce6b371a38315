"""Settings of the attention service, from the environment (``SENSORIMOTOR_ATTENTION_*``)."""

from __future__ import annotations

from pydantic import DirectoryPath, Field, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from sensorimotor_services.common import check_camera_names

TRAINING_CODE = ("sensorimotor.zoom.cascade", "sensorimotor.zoom.features", "sensorimotor.zoom.hog",
                 "sensorimotor.zoom.augment", "sensorimotor.zoom.config",
                 "sensorimotor.llm.estimators", "sensorimotor.hand.render",
                 "sensorimotor.hand.dataset", "sensorimotor.hand.postures",
                 "sensorimotor_services.attention.training")
"""Modules whose code shapes the trained cascade (part of its cache key)."""


class AttentionSettings(BaseSettings):
    """Everything the attention service can be told (prefix ``SENSORIMOTOR_ATTENTION_``)."""

    model_config = SettingsConfigDict(env_prefix="SENSORIMOTOR_ATTENTION_", frozen=True,
                                      allow_inf_nan=False)

    cameras: str = Field("hand", description="comma-separated hand cameras to watch")
    posture_model: str = Field("hand-posture", description="PSOM model: fingertips -> posture")
    posture_timeout_s: float = Field(5.0, gt=0, description="wait this long for the PSOM server")
    model_dir: DirectoryPath | None = Field(None, description="load a trained zoom cascade "
                                            "from this existing folder (default: the cache, "
                                            "else train and cache)")
    train_images: int = Field(200, ge=10, le=5000, description="rendered training hands")
    augment_to: int = Field(800, ge=0, description="augmented training images (0: none)")
    seed: int = Field(0, ge=0, description="seed of the training hands and the cascade")

    @field_validator("cameras")
    @classmethod
    def _some_camera(cls, cameras: str) -> str:
        if not any(c.strip() for c in cameras.split(",")):
            raise ValueError("name at least one hand camera to watch, e.g. hand")
        return check_camera_names(cameras, every=True)

    def recipe(self) -> dict:
        """What shapes the trained cascade (its cache key): these settings and the code."""
        from sensorimotor_services.trained import code_digest

        return {**self.model_dump(include={"train_images", "augment_to", "seed"}),
                "code": code_digest(*TRAINING_CODE)}


def load_settings(**overrides) -> AttentionSettings:
    """The settings from the environment, with explicit ``overrides`` (None values ignored)."""
    return AttentionSettings(**{k: v for k, v in overrides.items() if v is not None})
