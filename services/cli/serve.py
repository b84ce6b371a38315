"""``sensorimotor serve SERVICE``: start one service (or the router) alone, e.g. on another host.

    sensorimotor serve router --listen tcp/0.0.0.0:7447          # on the host everyone joins
    sensorimotor serve psom --connect tcp/HOST:7447              # anywhere else
"""

from __future__ import annotations

from sensorimotor_services import registry
from sensorimotor_services.common import (
    add_zenoh_arguments,
    die_with_parent,
    setup_logging,
    zenoh_settings_from,
)


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "serve", help="start one service alone (for multi-host use)",
        description="Start one service in this process and serve until Ctrl-C or SIGTERM. "
                    "A router on another host is joined in client mode.")
    sub = parser.add_subparsers(dest="service", metavar="SERVICE", required=True)
    for name in [registry.ROUTER, *registry.available()]:
        module = registry.load(name)
        p = sub.add_parser(name, help=module.DESCRIPTION, description=module.DESCRIPTION)
        module.add_arguments(p)
        add_zenoh_arguments(p, joins=name != registry.ROUTER)
        p.set_defaults(func=_runner(name))


def _runner(name: str):
    def run(args) -> int:
        setup_logging(args.log_level)
        die_with_parent()
        return registry.load(name).run(args, zenoh_settings_from(args))
    return run
