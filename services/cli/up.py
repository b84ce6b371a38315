"""``sensorimotor up``: the whole system on this machine, each service in its own process.

It starts a Zenoh router (``sensorimotor serve router``), then each service
(``sensorimotor serve NAME``) in the order of the registry, waits until each holds
its liveliness token, prints where to reach the system, and on Ctrl-C (or SIGTERM)
stops the services, then the router. Children also end if ``up`` itself is killed.

Which services: ``--services LIST``, else every one whose ``in_up`` does not say no;
a service with ``in_up`` is opt-in, started when its own option asks for it (the
recorder with ``--record``), with or without ``--services``. Every service's
arguments are worked out, and refused if wrong, before any process starts.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, replace

from sensorimotor.service.base import stop_on_signals
from sensorimotor.service.client import AliveServices
from sensorimotor.service.config import (
    DEFAULT_ROUTER_ENDPOINT,
    check_endpoint,
    endpoint_port,
    open_session,
    remote_settings,
    zenoh_config,
)
from sensorimotor.service.errors import ConfigError, ServiceError
from sensorimotor.service.keys import DEFAULT_NAMESPACE, check_namespace
from sensorimotor_services import registry
from sensorimotor_services.common import PARENT_ENV, CommonSettings, setup_logging

START_TIMEOUT = 60.0
POSE = {"x": 0.6579, "y": -0.0197, "z": -0.0314, "ax": 0.9853, "ay": 0.0331, "az": -0.1677,
        "nx": -0.1696, "ny": 0.313, "nz": -0.9345}
"""The pose of the banner's example (the gateway's OpenAPI example too)."""
STOP_TIMEOUT = 10.0


def register(subparsers) -> None:
    names = registry.available()
    always = [n for n in names if not hasattr(registry.load(n), "in_up")]
    parser = subparsers.add_parser(
        "up", help="start the whole system here (a Zenoh router and every service, each in "
                   "its own process)",
        description=f"Start a Zenoh router and the services ({', '.join(always)}; the recorder "
                    "too with --record), each in its own process; print the gateway URL and "
                    "the Zenoh endpoint; Ctrl-C stops everything.")
    parser.add_argument("--services", metavar="LIST",
                        help=f"comma-separated subset to start (default: {','.join(always)}); "
                        "--record adds the recorder, to the default or to LIST")
    parser.add_argument("--zenoh-endpoint", metavar="ENDPOINT",
                        help="where the router listens (default $SENSORIMOTOR_ZENOH_ENDPOINT "
                        f"or {DEFAULT_ROUTER_ENDPOINT})")
    parser.add_argument("--namespace", metavar="NS",
                        help="key expression prefix (default $SENSORIMOTOR_NAMESPACE or "
                        f"{DEFAULT_NAMESPACE})")
    parser.add_argument("--log-level", default="INFO",
                        choices=("DEBUG", "INFO", "WARNING", "ERROR"),
                        help="of every process (default INFO)")
    parser.add_argument("--zenoh-config", metavar="FILE",
                        help="a Zenoh JSON5 configuration (TLS, lease, access control) that the "
                        "router, every service and up's own session start from (default "
                        "$SENSORIMOTOR_ZENOH_CONFIG)")
    parser.add_argument("--demo", choices=("reach",),
                        help="once everything is up, run this demo against it (printing its "
                        "table), then keep serving until Ctrl-C")
    parser.add_argument("--demo-args", default="", metavar="ARGS",
                        help="extra arguments for the demo, e.g. '--plot out/reach.png'")
    for name in names:
        module = registry.load(name)
        if hasattr(module, "add_up_arguments"):
            module.add_up_arguments(parser.add_argument_group(name))
    parser.set_defaults(func=run)


@dataclass
class Child:
    name: str
    process: subprocess.Popen


def _chosen(args: argparse.Namespace) -> list[str]:
    """``--services`` (default: all but the opt-in ones), and the opt-in ones asked for."""
    known = registry.available()
    if not args.services:
        return [n for n in known
                if getattr(registry.load(n), "in_up", lambda _a: True)(args)]
    wanted = [s.strip() for s in args.services.split(",") if s.strip()]
    unknown = [s for s in wanted if s not in known]
    if unknown:
        raise ConfigError(f"unknown service(s) {unknown}; known: {', '.join(known)}")
    return [n for n in known if n in wanted or _asked_for(n, args)]


def _asked_for(name: str, args: argparse.Namespace) -> bool:
    """Whether an opt-in service (one with ``in_up``) was asked for by its own option."""
    module = registry.load(name)
    return hasattr(module, "in_up") and module.in_up(args)


def _serve_argvs(args: argparse.Namespace, names: list[str]) -> dict[str, list[str]]:
    """The ``serve`` arguments of each service (its ``up_argv`` refuses what cannot work)."""
    argvs = {}
    for name in names:
        module = registry.load(name)
        argvs[name] = module.up_argv(args) if hasattr(module, "up_argv") else []
    return argvs


def _spawn(argv: list[str]) -> subprocess.Popen:
    env = {**os.environ, PARENT_ENV: str(os.getpid())}
    # Six processes share the cores: BLAS threads would only wait on each other (measured
    # 3-40x slower small solves on 2 busy cores). An explicit setting still wins.
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
        env.setdefault(var, "1")
    return subprocess.Popen([sys.executable, "-m", "sensorimotor_services.cli.main", *argv],
                            env=env)


def _wait_for_port(endpoint: str, process: subprocess.Popen, timeout: float) -> None:
    host = endpoint.split("/", 1)[1].rsplit(":", 1)[0].strip("[]")
    port = endpoint_port(endpoint)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise ConfigError(f"the router exited ({process.returncode}): is {endpoint} in use?")
        try:
            with socket.create_connection((host, port), timeout=0.2):
                return
        except OSError:
            time.sleep(0.02)
    raise ConfigError(f"the router did not listen on {endpoint} within {timeout:g} s")


def run(args: argparse.Namespace) -> int:
    setup_logging(args.log_level)
    env = CommonSettings()  # what an option does not say, as every service reads it
    endpoint = check_endpoint(args.zenoh_endpoint or env.zenoh_endpoint)
    namespace = check_namespace(args.namespace or env.namespace)
    config_file = args.zenoh_config or env.zenoh_config
    names = _chosen(args)
    argvs = _serve_argvs(args, names)
    stop = threading.Event()
    stop_on_signals(stop)
    children: list[Child] = []
    common = ["--namespace", namespace, "--log-level", args.log_level]
    if config_file:
        common += ["--zenoh-config", config_file]
    own = replace(remote_settings(endpoint, namespace), config_file=config_file)
    zenoh_config(own)  # a missing or malformed --zenoh-config fails here, before any process
    try:
        router = _spawn(["serve", "router", "--listen", endpoint, *common])
        children.append(Child("router", router))
        _wait_for_port(endpoint, router, 10.0)
        with open_session(own) as session, AliveServices(session, own.keys) as alive:
            for name in names:
                children.append(Child(name, _spawn(["serve", name, "--connect", endpoint,
                                                    *common, *argvs[name]])))
            _wait_started(children, alive, names, stop)
            if not stop.is_set():
                _banner(args, endpoint, namespace, names, children)
                if args.demo:
                    _run_demo(args, endpoint, namespace, config_file, stop)
                _watch(children, stop)
        return 0 if all(c.process.returncode in (None, 0) for c in children) else 1
    except ServiceError as exc:
        print(f"sensorimotor up: {exc}", file=sys.stderr)
        return 1
    finally:
        _stop_all(children)


def _wait_started(children: list[Child], alive: AliveServices, names: list[str],
                  stop: threading.Event) -> None:
    deadline = time.monotonic() + START_TIMEOUT
    while not stop.is_set():
        dead = [c for c in children if c.process.poll() is not None]
        if dead:
            raise ConfigError(f"{dead[0].name} exited with code {dead[0].process.returncode} "
                              "while starting (see its log above)")
        if alive.wait_for(names, 0.1):
            return
        if time.monotonic() > deadline:
            missing = [n for n in names if not alive.is_alive(n)]
            raise ConfigError(f"{', '.join(missing)} did not start within {START_TIMEOUT:g} s")


def _banner(args, endpoint: str, namespace: str, names: list[str], children) -> None:
    lines = ["", "sensorimotor is up:"]
    if "gateway" in names:
        url = registry.load("gateway").url(args)
        lines += [f"  gateway        {url}   (API docs: {url}/docs)"]
    lines += [f"  zenoh endpoint {endpoint}   (namespace {namespace})",
              "  processes      " + ", ".join(f"{c.name} {c.process.pid}" for c in children)]
    if "gateway" in names:
        url = registry.load("gateway").url(args)
        lines += ["  try (inverse kinematics of the PUMA arm: a pose in, the joint angles out):",
                  f"    curl -s {url}/v1/models/puma-ik/complete "
                  "-H 'content-type: application/json' -d \\",
                  f"      '{json.dumps({'given': POSE}, separators=(',', ':'))}'"]
    lines += ["Ctrl-C stops everything.", ""]
    print("\n".join(lines), flush=True)


def _run_demo(args, endpoint: str, namespace: str, config_file: str | None,
              stop: threading.Event) -> None:
    """``sensorimotor demo NAME`` against this system; the system stays up whatever it says."""
    extra = ["--zenoh-config", config_file] if config_file else []
    demo = _spawn(["demo", args.demo, "--connect", endpoint, "--namespace", namespace,
                   *extra, *shlex.split(args.demo_args)])
    while demo.poll() is None:
        if stop.wait(0.2):
            demo.terminate()
            demo.wait(STOP_TIMEOUT)
            return
    print(f"sensorimotor up: demo {args.demo} finished with code {demo.returncode}; "
          "the system stays up, Ctrl-C stops everything.", flush=True)


def _watch(children: list[Child], stop: threading.Event) -> None:
    """Until Ctrl-C/SIGTERM, or until a child dies (then everything stops)."""
    while not stop.wait(0.2):
        for child in children:
            if child.process.poll() is not None:
                print(f"sensorimotor up: {child.name} exited with code "
                      f"{child.process.returncode}; stopping everything", file=sys.stderr)
                return


def _stop_all(children: list[Child]) -> None:
    """SIGTERM the services (newest first), then the router; SIGKILL what hangs."""
    for child in reversed(children):
        if child.process.poll() is None:
            child.process.send_signal(signal.SIGTERM)
        try:
            child.process.wait(STOP_TIMEOUT)
        except subprocess.TimeoutExpired:
            print(f"sensorimotor up: {child.name} did not stop in {STOP_TIMEOUT:g} s; killing it",
                  file=sys.stderr)
            child.process.kill()
            child.process.wait()
