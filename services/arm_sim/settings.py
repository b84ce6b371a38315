"""Settings of the arm simulator, from the environment (``SENSORIMOTOR_ARM_SIM_*``) by a factory."""

from __future__ import annotations

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from sensorimotor.scenes.shapes import CLASS_NAMES
from sensorimotor_services.common import check_camera_names


class ArmSimSettings(BaseSettings):
    """Everything the arm simulator can be told (environment prefix ``SENSORIMOTOR_ARM_SIM_``)."""

    model_config = SettingsConfigDict(env_prefix="SENSORIMOTOR_ARM_SIM_", frozen=True,
                                      allow_inf_nan=False)

    tick_hz: float = Field(100.0, gt=0, le=1000, description="simulation steps per second")
    state_rate_hz: float = Field(10.0, ge=0, le=200, description="arm states published per "
                                 "second and arm (0: none)")
    camera: str = Field("table", description="name of the table camera")
    camera_rate_hz: float = Field(5.0, ge=0, le=60, description="table images per second "
                                  "(0: none)")
    camera_width: int = Field(160, ge=16, le=1024)
    camera_height: int = Field(120, ge=16, le=1024)
    camera_fov_deg: float = Field(45.0, gt=1, lt=170, description="vertical field of view")
    camera_distance: float = Field(0.45, gt=0.05, le=3.0, description="height above the table "
                                   "(m); the camera looks straight down at its centre")
    hand_camera: str = Field("hand", description="name of the hand camera")
    hand_rate_hz: float = Field(0.0, ge=0, le=60, description="hand images per second (0, the "
                                "default: none; each image makes the attention service ask the "
                                "PSOM server for a posture, so it is off unless asked for)")
    hand_seed: int = Field(0, ge=0, description="seed of the hand's random posture walk")
    scene_seed: int = Field(0, ge=0, description="seed of the toy layout")
    objects: str = Field("", description="comma-separated toy classes on the table (default: "
                         f"n_objects drawn from {', '.join(CLASS_NAMES)})")
    n_objects: int = Field(4, ge=1, le=6, description="toys drawn when 'objects' is empty")
    max_speed: float = Field(2.0, gt=0, le=20, description="largest joint speed (rad/s)")
    move_timeout_s: float = Field(30.0, gt=0, le=600, description="default wait of a move")

    @field_validator("camera", "hand_camera")
    @classmethod
    def _camera_name(cls, name: str) -> str:
        if not name.strip():
            raise ValueError("name the camera, e.g. table")
        return check_camera_names(name)


def load_settings(**overrides) -> ArmSimSettings:
    """The settings from the environment, with explicit ``overrides`` (None values ignored)."""
    return ArmSimSettings(**{k: v for k, v in overrides.items() if v is not None})
