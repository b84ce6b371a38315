"""``sensorimotor serve arm-sim``: the arm simulator as a process (registry entry)."""

from __future__ import annotations

import argparse

from sensorimotor.service.config import ZenohSettings
from sensorimotor_services.common import (
    non_negative_float,
    non_negative_int,
    positive_float,
)

DESCRIPTION = ("the arm simulator: PUMA 560 and redundant arm beside a toy table in pybullet, "
               "table and hand cameras")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_up_arguments(parser)
    parser.add_argument("--state-rate", type=non_negative_float, metavar="HZ",
                        help="arm states per second and arm (default 10; 0: none)")
    parser.add_argument("--max-speed", type=positive_float, metavar="RAD_S",
                        help="largest joint speed (default 2 rad/s)")


def add_up_arguments(parser: argparse.ArgumentParser) -> None:
    """The scene and camera options, which ``sensorimotor up`` passes on as well."""
    parser.add_argument("--objects", metavar="LIST",
                        help="comma-separated toy classes on the table (default: 4 drawn)")
    parser.add_argument("--scene-seed", type=non_negative_int, metavar="N",
                        help="seed of the toy layout (default 0)")
    parser.add_argument("--camera-rate", type=non_negative_float, metavar="HZ",
                        help="table camera images per second (default 5; 0: none)")
    parser.add_argument("--hand-rate", type=non_negative_float, metavar="HZ",
                        help="hand camera images per second for the attention service "
                        "(default 0: none; e.g. 2)")


def up_argv(args: argparse.Namespace) -> list[str]:
    argv = []
    for option, value in (("--objects", args.objects), ("--scene-seed", args.scene_seed),
                          ("--camera-rate", args.camera_rate), ("--hand-rate", args.hand_rate)):
        if value is not None:
            argv += [option, str(value)]
    return argv


def run(args: argparse.Namespace, zenoh_settings: ZenohSettings) -> int:
    # imported here: 'sensorimotor --help' and 'up' need only the options above; the
    # settings first, so that a wrong one is refused before pybullet loads
    from sensorimotor_services.arm_sim.settings import load_settings

    settings = load_settings(objects=args.objects, scene_seed=args.scene_seed,
                             camera_rate_hz=args.camera_rate, hand_rate_hz=args.hand_rate,
                             state_rate_hz=args.state_rate, max_speed=args.max_speed)
    from sensorimotor_services.arm_sim.service import ArmSimulator

    return ArmSimulator(zenoh_settings, settings).run()
