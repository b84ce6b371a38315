"""The services that ``sensorimotor up`` and ``sensorimotor serve`` know.

A service plugs in with one entry in :data:`SERVICES` (name -> module path); ``up``
starts them in this order. The module provides:

- ``DESCRIPTION``: one line for ``--help``;
- ``add_arguments(parser)``: its own options for ``sensorimotor serve NAME``;
- ``run(args, zenoh_settings) -> int``: serve until SIGINT/SIGTERM (a typed ``main``);

and optionally:

- ``add_up_arguments(parser)``: options ``sensorimotor up`` takes on its behalf
  (e.g. ``--port`` for the gateway); names must not clash with other services';
- ``up_argv(args) -> list[str]``: the ``serve`` arguments ``up`` passes it, from those;
  it may raise ``ConfigError`` (``up`` asks every service before it starts any);
- ``in_up(args) -> bool``: makes the service opt-in: ``up`` starts it when this says
  yes, with or without ``--services`` (e.g. the recorder when ``--record`` is given).

Every service declares the liveliness token ``<ns>/alive/NAME`` once it is ready; that
is how ``up`` knows it started. The Zenoh router is not a service: it is
``sensorimotor serve router``, started first by ``up``.
"""

from __future__ import annotations

import importlib
import importlib.util
from types import ModuleType

SERVICES: dict[str, str] = {
    "psom": "sensorimotor_services.psom_server.main",
    "gateway": "sensorimotor_services.gateway.main",
    "recorder": "sensorimotor_services.recorder.main",
    "arm-sim": "sensorimotor_services.arm_sim.main",
    "vision": "sensorimotor_services.vision.main",
    "attention": "sensorimotor_services.attention.main",
}

ROUTER = "router"
ROUTER_MODULE = "sensorimotor_services.router"


def available() -> list[str]:
    """Names of the services whose module exists in this installation, in start order."""
    return [name for name, module in SERVICES.items()
            if importlib.util.find_spec(module) is not None]


def load(name: str) -> ModuleType:
    """The module of service ``name`` (or of the router)."""
    return importlib.import_module(ROUTER_MODULE if name == ROUTER else SERVICES[name])
