"""What every service process shares: Zenoh options from the command line and environment,
and logging."""

from __future__ import annotations

import argparse
import ctypes
import errno
import logging
import math
import os
import signal
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Literal

import zenoh
from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

from sensorimotor.service.config import DEFAULT_ROUTER_ENDPOINT, ZenohSettings
from sensorimotor.service.keys import DEFAULT_NAMESPACE, is_valid_name

PARENT_ENV = "SENSORIMOTOR_PARENT_PID"
_LOOPBACK_HOSTS = ("127.", "localhost", "[::1]")


class CommonSettings(BaseSettings):
    """Zenoh settings every service reads from the environment (``SENSORIMOTOR_*``)."""

    model_config = SettingsConfigDict(env_prefix="SENSORIMOTOR_", frozen=True,
                                      extra="ignore")

    namespace: str = Field(DEFAULT_NAMESPACE, description="key expression prefix")
    zenoh_endpoint: str = Field(DEFAULT_ROUTER_ENDPOINT, description="the router's endpoint")
    zenoh_mode: Literal["peer", "client"] | None = Field(
        None, description="peer or client (default: by endpoint), as --mode")
    zenoh_config: str | None = Field(None, description="a Zenoh JSON5 configuration file "
                                     "(TLS, lease, access control) every session starts from")


def add_zenoh_arguments(parser: argparse.ArgumentParser, *, joins: bool = True,
                        namespace_default: str | None = None) -> None:
    """The Zenoh options; ``joins=False`` for the router, which listens and joins no one
    (no ``--connect``, ``--mode``); ``namespace_default`` says what ``--namespace``
    defaults to where that is not the environment's."""
    group = parser.add_argument_group("Zenoh")
    if joins:
        group.add_argument("--connect", metavar="ENDPOINT",
                           help="the Zenoh router to join (default $SENSORIMOTOR_ZENOH_ENDPOINT "
                           f"or {DEFAULT_ROUTER_ENDPOINT})")
    group.add_argument("--namespace", metavar="NS",
                       help="key expression prefix (default "
                       f"{namespace_default or '$SENSORIMOTOR_NAMESPACE or ' + DEFAULT_NAMESPACE})")
    if joins:
        group.add_argument("--mode", choices=("peer", "client"),
                           help="peer (default for a loopback router) or client (default for a "
                           "router on another host)")
    group.add_argument("--zenoh-config", metavar="FILE",
                       help="Zenoh JSON5 configuration to start from: TLS certificates, "
                       "lease, access control (default $SENSORIMOTOR_ZENOH_CONFIG)")
    group.add_argument("--log-level", default="INFO",
                       choices=("DEBUG", "INFO", "WARNING", "ERROR"), help="default INFO")


def _number_type(convert: type[int] | type[float], wanted: str,
                 accept: Callable[[float], bool]) -> Callable[[str], int | float]:
    """An argparse ``type``: a finite number that ``accept`` takes (the error names the
    option and says what was ``wanted``)."""
    def check(text: str) -> int | float:
        try:
            value = convert(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {wanted}, got {text!r}") from None
        if not (math.isfinite(value) and accept(value)):
            raise argparse.ArgumentTypeError(f"expected {wanted}, got {text}")
        return value

    check.__name__ = wanted  # argparse's own messages name the type by it
    return check


positive_int = _number_type(int, "a positive integer", lambda v: v > 0)
non_negative_int = _number_type(int, "an integer of 0 or more", lambda v: v >= 0)
positive_float = _number_type(float, "a number above 0", lambda v: v > 0)
non_negative_float = _number_type(float, "a number of 0 or more", lambda v: v >= 0)
tcp_port = _number_type(int, "a port number (1-65535)", lambda v: 1 <= v <= 65535)
megabytes = _number_type(float, "a size in MB of at least 0.01 (10 kB)", lambda v: v >= 0.01)


def key_expression(text: str) -> str:
    """An argparse ``type``: a Zenoh key expression (under the namespace), checked here so
    that a typo like ``camera//image`` is an option error, not a traceback later."""
    try:
        zenoh.KeyExpr(f"ns/{text}")
    except zenoh.ZError as exc:
        reason = str(exc).split(": ", 1)[-1].split(" at /", 1)[0]  # no Rust source path
        raise argparse.ArgumentTypeError(f"not a key expression: {text!r} ({reason})") from None
    return text


key_expression.__name__ = "a key expression"


def check_output(path: str | Path, *, folder: bool = False) -> None:
    """Raise the ``OSError`` that writing to ``path`` would raise, before the work that
    makes what is written: a benchmark or experiment of minutes must not end in a folder
    where its result file belongs, or in a place nobody can write (and lose its result).

    Nothing is made: an existing file is opened for appending (``/dev/null`` passes though
    its folder is not writable), and for a new one a scratch file is written and removed in
    the nearest folder that exists (permission bits alone do not tell: root passes them,
    ``/proc`` refuses anyway). ``folder``: ``path`` names a folder for several files.
    """
    path = Path(path)
    if path.is_symlink() and not path.exists():
        raise FileNotFoundError(errno.ENOENT, "a link to nothing", _shown(path))
    if not folder and path.is_dir():
        raise IsADirectoryError(errno.EISDIR, "a folder where a file is named", _shown(path))
    if folder and path.exists() and not path.is_dir():
        raise NotADirectoryError(errno.ENOTDIR, "a file where a folder is named",
                                 _shown(path))
    if not folder and path.exists():
        try:
            os.close(os.open(path, os.O_WRONLY | os.O_APPEND | os.O_NONBLOCK))
        except OSError as exc:
            raise type(exc)(exc.errno, exc.strerror, _shown(path)) from None
        return
    ancestor = path if folder else path.parent
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise NotADirectoryError(errno.ENOTDIR, "a file on the way to it", _shown(ancestor))
    try:
        with tempfile.TemporaryFile(dir=ancestor, prefix=".sensorimotor-check-"):
            pass
    except OSError as exc:  # named by the folder: the scratch file's name means nothing
        raise type(exc)(exc.errno, f"{exc.strerror} (writing in it)", _shown(ancestor)) from None


def write_output(path: str | Path, text: str) -> None:
    """Write ``text`` (UTF-8) to the output file ``path``, making its folder first (the
    writing half of :func:`check_output`)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")


def _shown(path: Path) -> str:
    return os.path.abspath(path)


def output_file(text: str) -> str:
    """An argparse ``type``: a file the command writes when it is done (:func:`check_output`
    at once, so the error names the option instead of ending the work)."""
    try:
        check_output(text)
    except OSError as exc:
        raise argparse.ArgumentTypeError(f"cannot use {exc.filename}: {exc.strerror}") from None
    return text


output_file.__name__ = "an output file"


def check_camera_names(text: str, *, every: bool = False) -> str:
    """``text`` if each of its comma-separated cameras can be a key chunk (with ``every``,
    ``*`` too), for a settings validator: a name like ``a/b`` or ``x*`` made the camera's
    key a pattern or another key (a traceback, or warnings at every frame)."""
    bad = [c.strip() for c in text.split(",")
           if c.strip() and not (is_valid_name(c.strip()) or (every and c.strip() == "*"))]
    if bad:
        raise ValueError(f"{', '.join(map(repr, bad))} cannot be a camera name: use letters, "
                         "digits, '_', '.', '-' (at most 64 characters), e.g. table")
    return text


def is_loopback_endpoint(endpoint: str) -> bool:
    address = endpoint.split("/", 1)[-1]
    return address.startswith(_LOOPBACK_HOSTS)


def zenoh_settings_from(args: argparse.Namespace) -> ZenohSettings:
    """Zenoh settings from ``--connect/--namespace/--mode`` over the environment.

    A router on loopback is joined as a peer (listening on loopback only); a router
    elsewhere as a client, so that nothing listens beyond this machine by default.
    """
    env = CommonSettings()
    endpoint = getattr(args, "connect", None) or env.zenoh_endpoint
    mode = getattr(args, "mode", None) or env.zenoh_mode or (
        "peer" if is_loopback_endpoint(endpoint) else "client")
    namespace = getattr(args, "namespace", None) or env.namespace
    config_file = getattr(args, "zenoh_config", None) or env.zenoh_config
    return ZenohSettings(mode=mode, connect=(endpoint,), namespace=namespace,  # type: ignore
                         config_file=config_file)


def setup_logging(level: str = "INFO") -> None:
    logging.basicConfig(level=getattr(logging, level, logging.INFO), stream=sys.stderr,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    import zenoh

    zenoh.init_log_from_env_or("error")


def die_with_parent(grace_s: float = 8.0) -> None:
    """If started by ``sensorimotor up``, end when it ends, even if it is killed (Linux).

    The kernel sends SIGTERM when the parent dies, which starts the service's orderly stop.
    That stop can hang when the router went with the parent (closing a Zenoh session whose
    router vanished was seen to block for good in CI), so a watchdog thread also notices the
    parent's death and ends the process ``grace_s`` seconds later, stopped or not.
    """
    parent = os.environ.get(PARENT_ENV)
    if not parent:
        return
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    threading.Thread(target=_exit_after_parent, args=(int(parent), grace_s),
                     name="parent-watchdog", daemon=True).start()
    if str(os.getppid()) != parent:  # the parent died before we got here
        os.kill(os.getpid(), signal.SIGTERM)


def _exit_after_parent(parent: int, grace_s: float, poll_s: float = 0.5) -> None:
    while os.getppid() == parent:
        time.sleep(poll_s)  # polling: Linux offers no event for "my parent died" but a signal
    time.sleep(grace_s)
    logging.getLogger(__name__).warning(
        "parent %d is gone and the orderly stop did not finish in %.0f s: exiting", parent,
        grace_s)
    logging.shutdown()
    os._exit(1)
