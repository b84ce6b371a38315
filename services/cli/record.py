"""``sensorimotor record FILE [--duration S]``: record everything under the namespace to MCAP.

Runs the recorder service alone, against a running system (e.g. ``sensorimotor up``),
until Ctrl-C, SIGTERM or ``--duration`` seconds; in every case the file is finished.
The same service is ``sensorimotor serve recorder FILE`` and ``sensorimotor up --record FILE``.
"""

from __future__ import annotations

from sensorimotor_services.common import (
    add_zenoh_arguments,
    die_with_parent,
    setup_logging,
    zenoh_settings_from,
)
from sensorimotor_services.recorder import main as recorder_main


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "record", help="record every message and exchange to an MCAP file",
        description="Subscribe to everything under the namespace and write it to FILE "
                    "(MCAP with JSON Schema channels; opens in Foxglove and the mcap CLI). "
                    "Stops on Ctrl-C, SIGTERM or after --duration, finishing the file.")
    recorder_main.add_arguments(parser)
    add_zenoh_arguments(parser)
    parser.set_defaults(func=run)


def run(args) -> int:
    setup_logging(args.log_level)
    die_with_parent()
    return recorder_main.run(args, zenoh_settings_from(args))
