"""``sensorimotor serve psom``: the PSOM server as a process."""

from __future__ import annotations

import argparse
import logging
import time
from pathlib import Path

from sensorimotor.service.config import ZenohSettings
from sensorimotor_services.common import positive_int

DESCRIPTION = "the PSOM associative-memory server (completions, model uploads)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--models-dir", type=Path, metavar="DIR",
                        help="where uploaded models are kept (default "
                        "$SENSORIMOTOR_PSOM_MODELS_DIR or ~/.local/share/sensorimotor/models)")
    parser.add_argument("--no-builtins", action="store_true",
                        help="do not serve the built-in models")
    parser.add_argument("--workers", type=positive_int, metavar="N",
                        help="threads for single queries (default 4)")
    parser.add_argument("--batch-processes", type=positive_int, metavar="N",
                        help="processes for batches (default 1)")


def add_up_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--models-dir", type=Path, metavar="DIR",
                        help="the PSOM server's folder of uploaded models (default "
                        "$SENSORIMOTOR_PSOM_MODELS_DIR or ~/.local/share/sensorimotor/models)")


def up_argv(args: argparse.Namespace) -> list[str]:
    return ["--models-dir", str(args.models_dir)] if args.models_dir else []


def run(args: argparse.Namespace, zenoh_settings: ZenohSettings) -> int:
    # the settings first, so that a wrong one is refused before numba compiles anything
    from sensorimotor_services.psom_server.settings import ModelLimits, load_settings

    settings = load_settings(models_dir=args.models_dir, workers=args.workers,
                             batch_processes=args.batch_processes,
                             builtins=False if args.no_builtins else None)
    limits = ModelLimits()  # from SENSORIMOTOR_PSOM_* too: a wrong one is refused here
    settings.resolved_models_dir().mkdir(parents=True, exist_ok=True)  # or say why it cannot
    from sensorimotor.psom import compile_search
    from sensorimotor_services.psom_server.server import PsomServer

    started = time.monotonic()
    compile_search()  # before liveliness: no query waits for numba (cached after a first run)
    if time.monotonic() - started > 2.0:
        logging.getLogger("sensorimotor.service.psom").info(
            "compiled the PSOM search in %.0f s (once per machine; cached from now on)",
            time.monotonic() - started)
    return PsomServer(zenoh_settings, settings, limits=limits).run()
