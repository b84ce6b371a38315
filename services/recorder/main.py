"""``sensorimotor serve recorder FILE`` and ``sensorimotor up --record FILE``: the recorder
as a process (registry entry; see :mod:`sensorimotor_services.registry`)."""

from __future__ import annotations

import argparse
import json
import os
import threading
import time
from pathlib import Path

from sensorimotor.service.config import ZenohSettings
from sensorimotor.service.errors import ConfigError
from sensorimotor_services.common import megabytes, non_negative_int, positive_float
from sensorimotor_services.recorder.service import Recorder, RecorderSettings

DESCRIPTION = "the recorder: every message and exchange of the namespace into an MCAP file"
TIME_FIELD = "{time}"
"""Replaced in a recording's name by the recorder's start time (UTC), e.g. 20261220T111500Z."""


def expand_time(path: Path, now: float | None = None) -> Path:
    """``path`` with every ``{time}`` replaced by the UTC time ``now`` (default: now), so a
    name like ``run-{time}.mcap`` is new at every start (a restarted recorder then never
    meets its earlier file)."""
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime(time.time() if now is None else now))
    return Path(str(path).replace(TIME_FIELD, stamp))


def add_recorder_options(parser) -> None:
    """The recorder's own options (``record``, ``serve recorder`` and ``up --record``)."""
    parser.add_argument("--flush-interval", type=positive_float, default=0.5, metavar="S",
                        help="longest time a message stays in memory (default 0.5 s: with the "
                        "queue and scheduling delays of a busy machine a kill then loses at "
                        "most the last second)")
    parser.add_argument("--rotate-size", type=megabytes, metavar="MB",
                        help="start a new part FILE_NNNN.mcap at this size")
    parser.add_argument("--rotate-duration", type=positive_float, metavar="S",
                        help="start a new part after this many seconds")
    parser.add_argument("--compression", choices=("zstd", "lz4", "none"), default="zstd",
                        help="chunk compression (default zstd)")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace FILE if it exists (default: refuse to start, so that "
                        "nothing recorded is lost; or put {time} in the name)")
    parser.add_argument("--nice", type=non_negative_int, default=10, metavar="N",
                        help="lower the recorder's CPU priority by N (default 10), so that on "
                        "a busy machine it yields to the exchanges it records (it queues "
                        "and drops nothing meanwhile); 0 keeps it equal")


def json_object(text: str) -> dict:
    """argparse ``type``: a JSON object (the error says where the JSON is wrong)."""
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise argparse.ArgumentTypeError(f"not valid JSON ({exc}): {text!r}") from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"expected a JSON object {{...}}, got {text!r}")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE", type=Path,
                        help="the MCAP file to write; {time} in the name becomes the start "
                        "time (UTC), e.g. run-{time}.mcap -> run-20261220T111500Z.mcap")
    parser.add_argument("--duration", type=positive_float, metavar="S",
                        help="stop after S seconds")
    parser.add_argument("--system-config", metavar="JSON", type=json_object, default="{}",
                        help="configuration of the whole system (a JSON object), kept in the "
                        "file's metadata")
    add_recorder_options(parser)


def add_up_arguments(parser) -> None:
    parser.add_argument("--record", metavar="FILE", type=Path,
                        help="also start the recorder (added to --services too), writing "
                        "everything to FILE (MCAP)")
    parser.add_argument("--record-overwrite", action="store_true", dest="overwrite",
                        help="with --record: replace FILE if it exists (default: refuse)")
    parser.add_argument("--record-rotate-size", type=megabytes, metavar="MB",
                        dest="rotate_size",
                        help="with --record: start a new part FILE_NNNN.mcap at this size")
    parser.add_argument("--record-rotate-duration", type=positive_float, metavar="S",
                        dest="rotate_duration",
                        help="with --record: start a new part after this many seconds")


def in_up(args: argparse.Namespace) -> bool:
    """``up`` starts the recorder only with ``--record`` (which also adds it to ``--services``)."""
    return getattr(args, "record", None) is not None


def up_argv(args: argparse.Namespace) -> list[str]:
    if args.record is None:
        raise ConfigError("the recorder needs --record FILE, the MCAP file to write "
                          "(e.g. --record run.mcap)")
    system = {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()
              if k != "func" and isinstance(v, str | int | float | bool | Path | type(None))}
    argv = [str(args.record), "--system-config", json.dumps(system)]
    if args.rotate_size:
        argv += ["--rotate-size", str(args.rotate_size)]
    if args.rotate_duration:
        argv += ["--rotate-duration", str(args.rotate_duration)]
    if getattr(args, "overwrite", False):
        argv.append("--overwrite")
    return argv


def settings_from(args: argparse.Namespace) -> RecorderSettings:
    """Recorder settings from the options of :func:`add_arguments`."""
    return RecorderSettings(
        path=expand_time(Path(args.file)), flush_interval=args.flush_interval,
        rotate_bytes=int(args.rotate_size * 1e6) if args.rotate_size else None,
        rotate_seconds=args.rotate_duration, compression=args.compression,
        system=getattr(args, "system_config", None) or {},
        overwrite=getattr(args, "overwrite", False))


def run(args: argparse.Namespace, zenoh_settings: ZenohSettings) -> int:
    """Record until SIGINT/SIGTERM or ``--duration``; the file is finished either way."""
    recorder = Recorder(zenoh_settings, settings_from(args))
    # Measured (bench gateway --record, quiet 2-core machine): each recorded exchange 13 %
    # slower at nice 0, 9 % at nice 10; the recorder's ~0.13 ms of CPU per exchange then
    # waits for idle time instead of competing with the request path.
    nice = getattr(args, "nice", 0)
    if nice > 0:
        os.nice(nice)
    stop = threading.Event()
    timer = None
    if getattr(args, "duration", None):
        timer = threading.Timer(args.duration, stop.set)
        timer.daemon = True
        timer.start()
    try:
        recorder.run(stop)
    finally:
        if timer is not None:
            timer.cancel()
    print(f"recorded to {', '.join(map(str, recorder.paths))}", flush=True)
    return 0
