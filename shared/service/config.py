"""The one place that builds Zenoh configurations.

Defaults keep an installation to itself: sessions listen on loopback only,
multicast scouting is off (two installations on one network never find each other
by accident), and everything meets at a router on ``tcp/127.0.0.1:7447``
(``sensorimotor up`` starts it). For several hosts, run the router on one of them
and start services elsewhere in client mode against it (``sensorimotor serve
SERVICE --connect tcp/HOST:7447``). Key expressions are prefixed by a namespace
so that several installations can share a router.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field, replace
from typing import Literal

import zenoh

from sensorimotor.service.errors import ConfigError
from sensorimotor.service.keys import DEFAULT_NAMESPACE, Keys, check_namespace

DEFAULT_ROUTER_PORT = 7447
DEFAULT_ROUTER_ENDPOINT = f"tcp/127.0.0.1:{DEFAULT_ROUTER_PORT}"
LOOPBACK_ANY_PORT = "tcp/127.0.0.1:0"

Mode = Literal["peer", "client", "router"]
_ENDPOINT_RE = re.compile(r"^(tcp|udp|tls|quic|ws|unixsock-stream)/\S+$")


def check_endpoint(endpoint: str) -> str:
    """Return ``endpoint`` if it looks like a Zenoh locator such as ``tcp/127.0.0.1:7447``."""
    if not isinstance(endpoint, str) or not _ENDPOINT_RE.fullmatch(endpoint):
        raise ConfigError(
            f"Zenoh endpoint {endpoint!r} is not a locator: write it as PROTOCOL/HOST:PORT, "
            "e.g. tcp/127.0.0.1:7447")
    return endpoint


def endpoint_port(endpoint: str) -> int | None:
    """The port of a ``tcp/HOST:PORT`` endpoint, or None if it has none."""
    match = re.search(r":(\d+)(#.*)?$", endpoint)
    return int(match.group(1)) if match else None


@dataclass(frozen=True)
class ZenohSettings:
    """How a process joins the Zenoh network.

    Attributes
    ----------
    mode : {"peer", "client", "router"}
        ``peer`` (default): a local service, connected to the router and listening on
        loopback. ``client``: connects to the router only (multi-host use).
        ``router``: the meeting point that ``sensorimotor up`` starts.
    connect : tuple of str
        Endpoints to connect to (the router).
    listen : tuple of str or None
        Endpoints to listen on; None means the mode's default (peer: loopback with a
        free port; client: none; router: the default router endpoint).
    namespace : str
        Prefix of every key expression.
    multicast_scouting : bool
        Off by default; turning it on lets sessions find each other over multicast.
    timestamping : bool
        On by default, in every mode: each sample carries its publisher's timestamp
        (a recording's publish time is then the publisher's clock, not the recorder's).
    """

    mode: Mode = "peer"
    connect: tuple[str, ...] = (DEFAULT_ROUTER_ENDPOINT,)
    listen: tuple[str, ...] | None = None
    namespace: str = DEFAULT_NAMESPACE
    multicast_scouting: bool = False
    timestamping: bool = True
    extra: tuple[tuple[str, str], ...] = field(default=())
    """Further ``(key, json5 value)`` pairs inserted into the Zenoh configuration."""
    config_file: str | None = None
    """A Zenoh JSON5 configuration file to start from (TLS certificates, lease, access
    control...); mode, endpoints, scouting and timestamping above are set over it."""

    def __post_init__(self) -> None:
        if self.mode not in ("peer", "client", "router"):
            raise ConfigError(f"Zenoh mode {self.mode!r} is not one of peer, client, router")
        for endpoint in (*self.connect, *(self.listen or ())):
            check_endpoint(endpoint)
        if self.mode == "client" and not self.connect:
            raise ConfigError("client mode needs a router endpoint to connect to (--connect)")
        check_namespace(self.namespace)

    @property
    def keys(self) -> Keys:
        """The key expressions of this namespace."""
        return Keys(self.namespace)

    def listen_endpoints(self) -> tuple[str, ...]:
        """The endpoints this session listens on, after mode defaults."""
        if self.listen is not None:
            return self.listen
        return {"peer": (LOOPBACK_ANY_PORT,), "client": (),
                "router": (DEFAULT_ROUTER_ENDPOINT,)}[self.mode]

    def with_changes(self, **changes) -> ZenohSettings:
        """A copy with some fields changed."""
        return replace(self, **changes)


def router_settings(endpoint: str = DEFAULT_ROUTER_ENDPOINT,
                    namespace: str = DEFAULT_NAMESPACE,
                    config_file: str | None = None) -> ZenohSettings:
    """The router of one installation, listening on ``endpoint``."""
    return ZenohSettings(mode="router", connect=(), listen=(endpoint,), namespace=namespace,
                         config_file=config_file)


def local_settings(endpoint: str = DEFAULT_ROUTER_ENDPOINT,
                   namespace: str = DEFAULT_NAMESPACE) -> ZenohSettings:
    """A service on the router's machine: a loopback peer connected to ``endpoint``."""
    return ZenohSettings(mode="peer", connect=(endpoint,), namespace=namespace)


def remote_settings(endpoint: str, namespace: str = DEFAULT_NAMESPACE) -> ZenohSettings:
    """A service on another machine: a client of the router at ``endpoint``."""
    return ZenohSettings(mode="client", connect=(endpoint,), namespace=namespace)


def zenoh_config(settings: ZenohSettings) -> zenoh.Config:
    """Build the :class:`zenoh.Config` for ``settings``."""
    config = zenoh.Config() if settings.config_file is None else _config_file(settings.config_file)
    config.insert_json5("mode", json.dumps(settings.mode))
    config.insert_json5("connect/endpoints", json.dumps(list(settings.connect)))
    config.insert_json5("listen/endpoints", json.dumps(list(settings.listen_endpoints())))
    config.insert_json5("scouting/multicast/enabled", json.dumps(settings.multicast_scouting))
    config.insert_json5("timestamping/enabled", json.dumps(settings.timestamping))
    for key, value in settings.extra:
        config.insert_json5(key, value)
    return config


def _config_file(path: str) -> zenoh.Config:
    try:
        return zenoh.Config.from_file(path)
    except (zenoh.ZError, OSError) as exc:
        raise ConfigError(f"cannot read the Zenoh configuration file {path}: {exc}") from exc


def open_session(settings: ZenohSettings) -> zenoh.Session:
    """Open a Zenoh session for ``settings``; a clear error if the network refuses it."""
    try:
        return zenoh.open(zenoh_config(settings))
    except zenoh.ZError as exc:
        where = ", ".join(settings.connect or settings.listen_endpoints())
        hint = ("is a router running there? start one with 'sensorimotor up' or "
                "'sensorimotor serve router'" if settings.mode == "client"
                else "is the port already in use?")
        raise ConfigError(f"cannot open a Zenoh {settings.mode} session on {where}: {exc}; "
                          f"{hint}") from exc
