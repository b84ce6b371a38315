"""Settings of the gateway, from the environment (``SENSORIMOTOR_GATEWAY_*``), built by a factory.

The API token comes from ``SENSORIMOTOR_API_TOKEN``. It is required when the gateway
binds to anything but loopback, and then checked as a bearer token on every
``/v1`` route (``/healthz`` and the docs stay open).
"""

from __future__ import annotations

import ipaddress

from pydantic import AliasChoices, Field, SecretStr, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

MIB = 1024 * 1024
TOKEN_ENV = "SENSORIMOTOR_API_TOKEN"
_PLACEHOLDERS = {"changeme", "change-me", "secret", "token", "password", "test", "example"}


def is_loopback(host: str) -> bool:
    """Whether binding to ``host`` keeps the gateway on this machine."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class GatewaySettings(BaseSettings):
    """Everything the gateway can be told."""

    model_config = SettingsConfigDict(env_prefix="SENSORIMOTOR_GATEWAY_", frozen=True,
                                      populate_by_name=True)

    host: str = Field("127.0.0.1", description="address to bind")
    port: int = Field(8000, ge=0, le=65535, description="port to bind (0: any free port)")
    api_token: SecretStr | None = Field(
        None, validation_alias=AliasChoices(TOKEN_ENV, "api_token"),
        description=f"bearer token for the /v1 routes (environment {TOKEN_ENV})")
    timeout_s: float = Field(10.0, gt=0, description="wait this long for a completion (504)")
    batch_timeout_s: float = Field(300.0, gt=0, description="wait this long for a batch (504)")
    admin_timeout_s: float = Field(60.0, gt=0, description="wait this long for a model change")
    max_body_bytes: int = Field(1 * MIB, ge=1024, description="largest body (413)")
    max_batch_body_bytes: int = Field(16 * MIB, ge=1024, description="largest batch body")
    max_model_body_bytes: int = Field(64 * MIB, ge=1024, description="largest model upload")
    record_http: bool = Field(True, description="publish each HTTP exchange for the recorder")

    @model_validator(mode="after")
    def _token_when_exposed(self) -> GatewaySettings:
        token = self.api_token.get_secret_value() if self.api_token else None
        if not is_loopback(self.host) and not token:
            raise ValueError(
                f"binding the gateway to {self.host} exposes it beyond this machine: set "
                f"{TOKEN_ENV} to a secret of at least 16 characters (or bind 127.0.0.1)")
        if token is not None and (len(token) < 16 or token.lower() in _PLACEHOLDERS):
            raise ValueError(f"{TOKEN_ENV} must be a real secret of at least 16 characters")
        return self


def load_settings(**overrides) -> GatewaySettings:
    """Settings from the environment, with explicit ``overrides`` (None values ignored)."""
    return GatewaySettings(**{k: v for k, v in overrides.items() if v is not None})
