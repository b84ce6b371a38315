"""``sensorimotor serve attention``: the attention service as a process (registry entry)."""

from __future__ import annotations

import argparse
from pathlib import Path

from sensorimotor.service.config import ZenohSettings
from sensorimotor_services.common import positive_int

DESCRIPTION = ("the attention service: hand images -> fingertips (zoom cascade) -> hand "
               "posture (the PSOM server's hand-posture model)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--cameras", metavar="LIST",
                        help="comma-separated hand cameras to watch (default hand)")
    parser.add_argument("--posture-model", metavar="NAME",
                        help="PSOM model from fingertips to posture (default hand-posture)")
    parser.add_argument("--model-dir", type=Path, metavar="DIR",
                        help="load a trained zoom cascade from DIR, an existing folder "
                        "(default: the cache "
                        "$SENSORIMOTOR_CACHE_DIR, else $XDG_CACHE_HOME/sensorimotor or "
                        "~/.cache/sensorimotor; else train)")
    parser.add_argument("--train-images", type=positive_int, metavar="N",
                        help="rendered training hands when training (default 200)")


def run(args: argparse.Namespace, zenoh_settings: ZenohSettings) -> int:
    # imported here: 'sensorimotor --help' and 'up' need only the options above; the
    # settings first, so that a wrong one is refused before the service loads
    from sensorimotor_services.attention.settings import load_settings

    settings = load_settings(cameras=args.cameras, posture_model=args.posture_model,
                             model_dir=args.model_dir, train_images=args.train_images)
    from sensorimotor_services.attention.service import AttentionService

    return AttentionService(zenoh_settings, settings).run()
