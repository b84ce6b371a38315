"""``sensorimotor serve vision``: the vision service as a process (registry entry)."""

from __future__ import annotations

import argparse
from pathlib import Path

from sensorimotor.service.config import ZenohSettings
from sensorimotor_services.common import positive_int

DESCRIPTION = ("the vision service: table camera images -> toys named and located on the "
               "table (Gabor jets, LLM classifier, back-projection)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--cameras", metavar="LIST",
                        help="cameras to watch (default table; * for all)")
    parser.add_argument("--model-dir", type=Path, metavar="DIR",
                        help="load a trained tabletop vision from DIR, an existing folder "
                        "(default: the cache "
                        "$SENSORIMOTOR_CACHE_DIR, else $XDG_CACHE_HOME/sensorimotor or "
                        "~/.cache/sensorimotor; else train)")
    parser.add_argument("--train-views", type=positive_int, metavar="N",
                        help="training views per class when training (default 20)")


def run(args: argparse.Namespace, zenoh_settings: ZenohSettings) -> int:
    # imported here: 'sensorimotor --help' and 'up' need only the options above; the
    # settings first, so that a wrong one is refused before the service loads
    from sensorimotor_services.vision.settings import load_settings

    settings = load_settings(cameras=args.cameras, model_dir=args.model_dir,
                             train_views_per_class=args.train_views)
    from sensorimotor_services.vision.service import VisionService

    return VisionService(zenoh_settings, settings).run()
