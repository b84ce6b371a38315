"""Settings of the PSOM server, read from the environment (``SENSORIMOTOR_PSOM_*``) by a factory."""

from __future__ import annotations

import os
from pathlib import Path

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict


def default_models_dir() -> Path:
    """``$XDG_DATA_HOME/sensorimotor/models`` (``~/.local/share/sensorimotor/models``)."""
    base = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(base) / "sensorimotor" / "models"


class ModelLimits(BaseSettings):
    """What an uploaded model may be; larger or degenerate ones are refused with a reason."""

    model_config = SettingsConfigDict(env_prefix="SENSORIMOTOR_PSOM_", frozen=True,
                                      allow_inf_nan=False)

    max_axes: int = Field(8, ge=1, description="largest intrinsic dimension d")
    max_nodes: int = Field(100_000, ge=2, description="largest number of grid nodes N")
    max_embedding_dim: int = Field(1024, ge=1, description="largest embedding dimension D")
    max_values: int = Field(5_000_000, ge=4, description="largest N * D")
    max_iter: int = Field(1000, ge=1, description="largest Levenberg-Marquardt iteration limit")
    max_n_starts: int = Field(64, ge=1, description="largest number of starts")
    max_work: float = Field(2e9, gt=0, description=(
        "largest worst-case work of one completion, nodes x D x (d + 1) x max_iter x "
        "n_starts (about 3 ns a unit here: 2e9 is some 6 s); larger models, or queries "
        "asking more starts, are refused"))
    max_batch_work: float = Field(1e12, gt=0, description="largest worst-case work of a "
                                  "batch (the sum over its queries)")


class PsomServerSettings(BaseSettings):
    """Everything the PSOM server can be told (environment prefix ``SENSORIMOTOR_PSOM_``)."""

    model_config = SettingsConfigDict(env_prefix="SENSORIMOTOR_PSOM_", frozen=True,
                                      allow_inf_nan=False)

    models_dir: Path | None = Field(
        None, description="folder where uploaded models are kept; "
        "default $XDG_DATA_HOME/sensorimotor/models")
    builtins: bool = Field(True, description="serve the built-in models")
    workers: int = Field(4, ge=1, le=64, description="threads answering single queries")
    batch_processes: int = Field(1, ge=1, le=16,
                                 description="processes answering batches (no GIL shared)")
    max_pending: int = Field(512, ge=1, description="queries waiting per lane before "
                             "'overloaded' errors")
    validate_replies: bool = Field(True, description="check each reply against its schema")
    max_request_bytes: int = Field(64 * 1024 * 1024, ge=1024, description="largest query "
                                   "payload over Zenoh (413 'payload_too_large' beyond)")

    def resolved_models_dir(self) -> Path:
        return self.models_dir if self.models_dir is not None else default_models_dir()


def load_settings(**overrides) -> PsomServerSettings:
    """The settings from the environment, with explicit ``overrides`` (None values ignored)."""
    return PsomServerSettings(**{k: v for k, v in overrides.items() if v is not None})
