"""The Zenoh router every service of an installation meets at (``sensorimotor serve router``)."""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import threading
from typing import NoReturn

from sensorimotor.service.base import stop_on_signals
from sensorimotor.service.config import DEFAULT_ROUTER_ENDPOINT, open_session, router_settings
from sensorimotor_services.common import PARENT_ENV

DESCRIPTION = "the Zenoh router the services meet at (started first by 'sensorimotor up')"
log = logging.getLogger("sensorimotor.service.router")
CLOSE_TIMEOUT = 5.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--listen", metavar="ENDPOINT", default=None,
                        help=f"where to listen (default {DEFAULT_ROUTER_ENDPOINT}; "
                        "tcp/0.0.0.0:7447 to accept other hosts)")


def run(args: argparse.Namespace, zenoh_settings) -> int:
    endpoint = args.listen or DEFAULT_ROUTER_ENDPOINT
    stop = threading.Event()
    stop_on_signals(stop)
    if os.environ.get(PARENT_ENV):
        # Under 'sensorimotor up', Ctrl-C reaches the whole process group at once; the router
        # must outlive the services so that they close their sessions cleanly (without it,
        # a service's close waited on the vanished router past up's 10 s). up stops it last.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        # and SIGTERM (from up, or the parent-death signal) ends it at once: a router keeps
        # no state, and a handler was seen never to run (an orphan after up was SIGKILLed).
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
    session = open_session(router_settings(endpoint, zenoh_settings.namespace,
                                           zenoh_settings.config_file))
    log.info("router started (pid %d): listening on %s", os.getpid(), endpoint)
    try:
        stop.wait()
    finally:
        _close_and_leave(session)  # ends the process: run never returns


def _close_and_leave(session) -> NoReturn:
    """Close the router's session and end the process at once, whatever hangs.

    A router whose peers vanished at once has been seen to hang in close for good (an
    orphan after 'up' was SIGKILLed in CI), and a TLS router in CI did not end within 15 s
    of SIGTERM although its close had a 5 s watchdog: the hang was past the watchdog, in
    the interpreter's exit, or kept the watchdog's thread from running. So: a watchdog
    thread for close, the kernel's alarm (no GIL needed; SIGALRM's default ends the process,
    exit -14, a visible failure rather than a hang) for a close that never lets it run, and
    os._exit instead of the interpreter's finalization, which a router (no state) needs
    none of.
    """
    watchdog = threading.Timer(CLOSE_TIMEOUT, os._exit, args=(0,))
    watchdog.daemon = True
    watchdog.start()
    signal.signal(signal.SIGALRM, signal.SIG_DFL)
    signal.alarm(int(2 * CLOSE_TIMEOUT))
    session.close()
    log.info("router stopped")
    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)
