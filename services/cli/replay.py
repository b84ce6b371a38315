"""``sensorimotor replay FILE``: re-send every recorded request, compare every reply.

Exit status 0 when every replayed exchange (and every answered stream) matches the
recording, 1 when any differs or could not be replayed; the differing exchanges are
printed with the place and size of each difference. The comparison rules are those
of :mod:`sensorimotor.recording.compare`; what is re-sent, those of
:mod:`sensorimotor_services.recorder.plan`.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from contextlib import ExitStack
from urllib.parse import urlsplit

import zenoh

from sensorimotor.recording import open_recording
from sensorimotor.recording.compare import DEFAULT_ATOL, DEFAULT_RTOL, VARYING_FIELDS, Tolerance
from sensorimotor.recording.errors import InvalidRecordingOptionError
from sensorimotor.service.config import open_session
from sensorimotor_services.cli.recordings import refuse_empty
from sensorimotor_services.common import (
    add_zenoh_arguments,
    key_expression,
    non_negative_float,
    output_file,
    positive_float,
    setup_logging,
    write_output,
    zenoh_settings_from,
)
from sensorimotor_services.recorder.plan import make_plan, recorded_namespace, unmatched_inputs
from sensorimotor_services.recorder.replay import ReplayOptions, replay
from sensorimotor_services.recorder.report import ReplayReport
from sensorimotor_services.recorder.system import LocalSystem, recorded_up_options
from sensorimotor_services.recorder.topics import INPUT_TOPICS

TOKEN_ENV = "SENSORIMOTOR_API_TOKEN"
REACH_S = 3.0
"""How long replay waits for a router or peer at the endpoints before it warns."""


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "replay", help="replay a recording as a regression test (exit 1 if any answer differs)",
        description="Re-send every request recorded in FILE (Zenoh queries, gateway HTTP "
                    "requests, stream inputs) to the running services, or with --start to a "
                    "system started for the purpose, and compare each answer with the "
                    "recorded one: numbers within --rtol/--atol, everything else exactly, "
                    "time stamps and latencies for presence only. Exit 0 if all match. A "
                    f"gateway that requires a token gets it from ${TOKEN_ENV}.")
    parser.add_argument("file", metavar="FILE",
                        help="the MCAP recording (a rotated one: its base name)")
    parser.add_argument("--rtol", type=non_negative_float, default=DEFAULT_RTOL,
                        help=f"relative tolerance for numbers (default {DEFAULT_RTOL:g})")
    parser.add_argument("--atol", type=non_negative_float, default=DEFAULT_ATOL,
                        help=f"absolute tolerance for numbers (default {DEFAULT_ATOL:g})")
    parser.add_argument("--ignore", action="append", default=[], metavar="KEY",
                        help="also skip the values of object keys matching KEY (shell "
                        f"pattern; repeatable; always skipped: {', '.join(VARYING_FIELDS)})")
    parser.add_argument("--json", metavar="REPORT", type=output_file,
                        help="write the full report as JSON")
    parser.add_argument("--junit", metavar="XML", type=output_file,
                        help="also write the report as JUnit XML, one test case per replayed "
                        "exchange (for CI systems' test views)")
    parser.add_argument("--start", action="store_true",
                        help="start a system of its own (sensorimotor up on free ports, fresh "
                        "models folder) instead of using the running one; a recording made "
                        "by 'up --record' gets the services, toys and camera rates it was "
                        "made with")
    parser.add_argument("--services", metavar="LIST",
                        help="with --start: services to start (default: as recorded)")
    parser.add_argument("--models-dir", metavar="DIR",
                        help="with --start: the PSOM server's models folder (default: a new one)")
    parser.add_argument("--gateway", default="http://127.0.0.1:8000", metavar="URL",
                        type=http_url,
                        help="the running gateway (default http://127.0.0.1:8000)")
    parser.add_argument("--via", choices=("auto", "zenoh", "http"), default="auto",
                        help="which exchanges to re-send (default auto: HTTP ones, and Zenoh "
                        "ones the gateway did not make)")
    parser.add_argument("--input", action="append", default=[], metavar="KEYEXPR",
                        type=key_expression,
                        help="a stream (key expression under the namespace) to publish again "
                        "and compare the services' answers to (repeatable)")
    parser.add_argument("--speed", type=non_negative_float, default=1.0, metavar="X",
                        help="pace of replayed inputs relative to the recording (default 1; "
                        "0: no pacing)")
    parser.add_argument("--settle", type=non_negative_float, default=5.0, metavar="S",
                        help="wait this long after the last input for answers (default 5)")
    parser.add_argument("--timeout", type=positive_float, default=30.0, metavar="S",
                        help="wait this long for each answer, and keep asking a service that "
                        "answers 503 while it starts this long (default 30)")
    parser.add_argument("--no-progress", action="store_true",
                        help="no progress bar (there is none when standard error is not a "
                        "terminal)")
    parser.add_argument("-v", "--verbose", action="store_true",
                        help="also list matching and left-out exchanges")
    add_zenoh_arguments(parser, namespace_default="the recording's own namespace")
    parser.set_defaults(func=run)


def http_url(text: str) -> str:
    """An argparse ``type``: an http(s) URL with a host, e.g. http://127.0.0.1:8000."""
    parts = urlsplit(text)
    if parts.scheme not in ("http", "https") or not parts.netloc:
        raise argparse.ArgumentTypeError(f"not an http(s) URL: {text!r} (e.g. "
                                         "http://127.0.0.1:8000)")
    return text


def run(args) -> int:
    setup_logging("WARNING" if args.log_level == "INFO" else args.log_level)
    refuse_empty(args.file)
    recording = open_recording(args.file)
    options = _options_from(args)
    _refuse_unmatched_inputs(recording, tuple(args.input))
    if not recording.complete:
        print(f"warning: {args.file} has no footer; replaying its complete chunks")
    for part, text in recording.damaged.items():
        print(f"error: {part} is damaged: {text}; the replay fails whatever it finds")
    plan = make_plan(recording, via=options.via, inputs=options.inputs)
    if args.start and not plan.steps:  # no system started for nothing
        report = ReplayReport(str(args.file), options.tolerance, skipped=plan.skipped,
                              damaged=recording.damaged)
        _emit(report, args)
        return report.exit_code()
    report = None
    try:
        with ExitStack() as stack:
            namespace = args.namespace or plan.namespace
            if args.start:
                up_options = _recorded_up_options(recording, args.services)
                if up_options:
                    print(f"starting the system as recorded: up {' '.join(up_options)}",
                          file=sys.stderr)
                system = stack.enter_context(LocalSystem(
                    namespace, services=args.services, models_dir=args.models_dir,
                    up_options=up_options))
                args.connect, args.mode = system.endpoint, "client"
                options = ReplayOptions(**{**options.__dict__,
                                           "gateway_url": system.gateway_url})
            args.namespace = namespace
            settings = zenoh_settings_from(args)
            session = stack.enter_context(open_session(settings))
            if not args.start:
                _warn_if_unreached(session, settings.connect)
            report = replay(recording, session, namespace=namespace, options=options,
                            source=str(args.file))
            _emit(report, args)  # before closing: a close can hang on a frozen peer
    except zenoh.ZError as exc:
        if report is None:
            raise
        print(f"warning: closing the Zenoh session failed ({exc})", file=sys.stderr)
    return report.exit_code()


def _options_from(args) -> ReplayOptions:
    return ReplayOptions(
        tolerance=Tolerance(args.rtol, args.atol, VARYING_FIELDS + tuple(args.ignore)),
        via=args.via, gateway_url=args.gateway, api_token=os.environ.get(TOKEN_ENV),
        timeout=args.timeout, inputs=INPUT_TOPICS + tuple(args.input), speed=args.speed,
        settle=args.settle, progress=sys.stderr.isatty() and not args.no_progress)


def _refuse_unmatched_inputs(recording, patterns: tuple[str, ...]) -> None:
    """A usage error for an ``--input`` that matches no recorded topic: it would publish
    nothing and compare nothing, and the replay would pass."""
    unmatched = unmatched_inputs(recording, patterns)
    if unmatched:
        namespace = recorded_namespace(recording)
        topics = sorted({t[len(namespace) + 1:] for t in recording.topics()
                         if t.startswith(namespace + "/") and "/exchange/" not in t
                         and not t.endswith("/gateway/http")})
        raise InvalidRecordingOptionError(
            f"--input {unmatched[0]!r} matches no stream of the recording (patterns are "
            f"under the namespace {namespace}, without it); its streams: "
            f"{', '.join(topics[:8]) or 'none'}{' ...' if len(topics) > 8 else ''}")


def _warn_if_unreached(session: zenoh.Session, endpoints: tuple[str, ...]) -> None:
    """Say at once when nothing answers at the endpoints (every Zenoh exchange would then
    fail with a line of its own, after the whole replay)."""
    deadline = time.monotonic() + REACH_S
    while time.monotonic() < deadline:
        if list(session.info.routers_zid()) or list(session.info.peers_zid()):
            return
        time.sleep(0.05)
    print(f"warning: nothing answers at {','.join(endpoints) or 'the default endpoint'}: "
          "Zenoh exchanges will fail; is the system up there ('sensorimotor up')? or pass "
          "--connect ENDPOINT, or --start", file=sys.stderr)


def _recorded_up_options(recording, services: str | None) -> list[str]:
    """The recording's ``up`` options, without its services when ``--services`` is given."""
    options = recorded_up_options(recording.metadata)
    if services and "--services" in options:
        i = options.index("--services")
        del options[i:i + 2]
    return options


def _emit(report, args) -> None:
    print(report.format(verbose=args.verbose), flush=True)
    if args.json:
        write_output(args.json, json.dumps(report.as_dict(), indent=2) + "\n")
    if args.junit:
        write_output(args.junit, report.as_junit())
