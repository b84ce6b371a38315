"""Settings of the gateway, from the environment (``SENSORIMOTOR_GATEWAY_*``), built by a factory.

The API token comes from ``SENSORIMOTOR_API_TOKEN``. It is required when the gateway
binds to anything but loopback, and then checked as a bearer token on every route but
``/healthz`` and the docs; one that is no real secret (:func:`token_problem`) is refused.
"""

from __future__ import annotations

import ipaddress

from pydantic import AliasChoices, Field, SecretStr, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

MIB = 1024 * 1024
TOKEN_ENV = "SENSORIMOTOR_API_TOKEN"
MIN_TOKEN_LENGTH = 16
MIN_TOKEN_SYMBOLS = 4
"""A token needs this many different characters (a random 16-hex-digit one has fewer
with probability about 1e-9)."""
PLACEHOLDERS = ("changeme", "change-me", "password", "secret", "token", "example", "test")
"""Words a real secret does not contain (``openssl rand -hex 16`` cannot make any)."""
_HOW = (f"set it to a random secret of at least {MIN_TOKEN_LENGTH} characters, e.g. "
        "$(openssl rand -hex 16)")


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
                                      populate_by_name=True, allow_inf_nan=False)

    host: str = Field("127.0.0.1", description="address to bind")
    port: int = Field(8000, ge=0, le=65535, description="port to bind (0: any free port)")
    api_token: SecretStr | None = Field(
        None, validation_alias=AliasChoices(TOKEN_ENV, "api_token"),
        description=f"bearer token for the /v1 routes (environment {TOKEN_ENV})")
    timeout_s: float = Field(10.0, gt=0, description="wait this long for a completion (504)")
    batch_timeout_s: float = Field(300.0, gt=0, description="wait this long for a batch (504)")
    admin_timeout_s: float = Field(60.0, gt=0, description="wait this long for a model change")
    max_body_bytes: int = Field(1 * MIB, ge=1024, description="largest body (413)")
    body_timeout_s: float = Field(30.0, gt=0, description="longest time a request's body may "
                                  "take to arrive (408): a client that stops mid-body is cut")
    max_batch_body_bytes: int = Field(16 * MIB, ge=1024, description="largest batch body")
    max_model_body_bytes: int = Field(64 * MIB, ge=1024, description="largest model upload")
    record_http: bool = Field(True, description="publish each HTTP exchange for the recorder")

    @model_validator(mode="after")
    def _token_when_exposed(self) -> GatewaySettings:
        token = self.api_token.get_secret_value() if self.api_token else None
        if not is_loopback(self.host) and not token:
            raise ValueError(
                f"binding the gateway to {self.host} exposes it beyond this machine: set "
                f"{TOKEN_ENV} to a secret of at least {MIN_TOKEN_LENGTH} characters (or bind "
                "127.0.0.1)")
        problem = None if token is None else token_problem(token)
        if problem is not None:
            raise ValueError(f"{TOKEN_ENV} {problem}: {_HOW}")
        return self


def token_problem(token: str) -> str | None:
    """Why ``token`` is no real secret (blank, short, spaced, trivial, a placeholder); None
    when it will do."""
    stripped = token.strip()
    if not stripped:
        return "is blank"
    if stripped != token:
        return ("has whitespace around it (HTTP strips it from headers, so no client could "
                "send it; a newline from a file?)")
    if any(c.isspace() for c in token):
        return "has whitespace in it (a bearer token cannot)"
    if len(token) < MIN_TOKEN_LENGTH:
        return f"has {len(token)} characters, fewer than {MIN_TOKEN_LENGTH}"
    if len(set(token)) < MIN_TOKEN_SYMBOLS:
        return f"uses only {len(set(token))} different character(s), a guessable secret"
    word = next((w for w in PLACEHOLDERS if w in token.lower()), None)
    if word is not None:
        return f"contains the placeholder word {word!r}"
    return None


def load_settings(**overrides) -> GatewaySettings:
    """Settings from the environment, with explicit ``overrides`` (None values ignored)."""
    return GatewaySettings(**{k: v for k, v in overrides.items() if v is not None})
