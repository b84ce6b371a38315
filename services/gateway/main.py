"""``sensorimotor serve gateway``: the gateway on uvicorn."""

from __future__ import annotations

import argparse
import contextlib
import signal
import threading
from collections.abc import Callable, Iterator

import uvicorn

from sensorimotor.service.config import ZenohSettings
from sensorimotor_services.common import tcp_port

DESCRIPTION = "the HTTP gateway (FastAPI): completions and models over HTTP"
DEFAULT_PORT = 8000


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--host", help="address to bind (default 127.0.0.1; any other needs "
                        "SENSORIMOTOR_API_TOKEN)")
    parser.add_argument("--port", type=tcp_port, help=f"port (default {DEFAULT_PORT})")


def add_up_arguments(parser: argparse.ArgumentParser) -> None:
    # No defaults here: what is not given comes from SENSORIMOTOR_GATEWAY_* in the gateway's
    # own settings, as for 'serve gateway'
    parser.add_argument("--port", type=tcp_port,
                        help="the gateway's HTTP port (default $SENSORIMOTOR_GATEWAY_PORT or "
                        f"{DEFAULT_PORT})")
    parser.add_argument("--host", help="the gateway's address (default "
                        "$SENSORIMOTOR_GATEWAY_HOST or 127.0.0.1; any other needs "
                        "SENSORIMOTOR_API_TOKEN)")


def up_argv(args: argparse.Namespace) -> list[str]:
    """The options given to ``up``, for ``serve gateway``; the settings are checked here, so
    that a bad one (a port, a missing token) stops ``up`` before any process starts."""
    _settings(args)
    return [*(["--port", str(args.port)] if args.port is not None else []),
            *(["--host", args.host] if args.host is not None else [])]


def url(args: argparse.Namespace) -> str:
    """The gateway's URL for ``up``'s banner: its options over the environment."""
    settings = _settings(args)
    return f"http://{settings.host}:{settings.port}"


def _settings(args: argparse.Namespace):
    from sensorimotor_services.gateway.settings import load_settings

    return load_settings(host=args.host, port=args.port)


class _Server(uvicorn.Server):
    """uvicorn that announces the gateway (liveliness token) once it is listening, and
    that exits with 0 after a graceful stop on SIGINT/SIGTERM (uvicorn re-raises the
    signal, which would end the process as if it had been killed)."""

    def __init__(self, config: uvicorn.Config, on_started: Callable[[], None]) -> None:
        super().__init__(config)
        self._on_started = on_started

    async def startup(self, sockets=None) -> None:
        await super().startup(sockets)
        if self.started:
            self._on_started()

    @contextlib.contextmanager
    def capture_signals(self) -> Iterator[None]:
        if threading.current_thread() is not threading.main_thread():
            yield
            return
        original = {sig: signal.signal(sig, self.handle_exit)
                    for sig in (signal.SIGINT, signal.SIGTERM)}
        try:
            yield
        finally:
            for sig, handler in original.items():
                signal.signal(sig, handler)


def run(args: argparse.Namespace, zenoh_settings: ZenohSettings) -> int:
    # imported here so that 'sensorimotor --help' and other commands do not load FastAPI
    from sensorimotor_services.gateway.app import create_app
    from sensorimotor_services.gateway.settings import load_settings

    # a wrong setting (SENSORIMOTOR_GATEWAY_*, the token) ends the command in one line that
    # names it: sensorimotor_services.cli.user_errors
    settings = load_settings(host=args.host, port=args.port)
    app = create_app(settings, zenoh_settings, announce=False)
    # loop "auto" takes uvloop (a dependency for this): measured 0.54 -> 0.48 ms of gateway
    # CPU per HTTP completion; the HTTP parser is httptools (also a dependency)
    config = uvicorn.Config(app, host=settings.host, port=settings.port, log_level="warning",
                            access_log=False, lifespan="on", timeout_graceful_shutdown=5,
                            loop="auto", http="httptools")
    server = _Server(config, app.state.link.announce)
    server.run()
    return 0 if server.started else 1

