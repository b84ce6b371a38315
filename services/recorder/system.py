"""A whole system of its own for ``sensorimotor replay --start`` (and the golden recordings).

It runs ``sensorimotor up`` as a child process on free loopback ports, with a fresh
models folder (built-in models only, unless one is given), waits for its banner
(printed once every service holds its liveliness token), and stops it on exit.
"""

from __future__ import annotations

import json
import os
import queue
import signal
import socket
import subprocess
import sys
import tempfile
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from sensorimotor.recording.errors import RecordingError

BANNER_END = "Ctrl-C stops everything."
START_TIMEOUT = 120.0
STOP_TIMEOUT = 30.0


def free_port() -> int:
    """A TCP port free on loopback now."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


class SystemStartError(RecordingError):
    """``sensorimotor up`` did not come up; the message holds the end of its log."""


RECORDED_UP_OPTIONS = (("services", "--services"), ("objects", "--objects"),
                       ("scene_seed", "--scene-seed"), ("camera_rate", "--camera-rate"),
                       ("hand_rate", "--hand-rate"))
"""``up`` options (recorded name, flag) that shape what a system answers: its services,
the toys on the table and the camera rates. Ports, folders and the recorder's own
options are left out: a replay's system has its own."""


def recorded_system(metadata: dict[str, Any]) -> dict[str, Any]:
    """The command-line options of the ``sensorimotor`` command that made a recording (the
    ``system`` entry of its ``configuration`` metadata, as the recorder stores it); {} when
    it holds none or is unreadable."""
    system = (metadata.get("configuration") or {}).get("system") or "{}"
    try:
        system = json.loads(system) if isinstance(system, str) else system
    except json.JSONDecodeError:
        return {}
    return system if isinstance(system, dict) else {}


def recorded_up_options(metadata: dict[str, Any]) -> list[str]:
    """The ``up`` options a recording made by ``sensorimotor up --record`` was made with
    (:data:`RECORDED_UP_OPTIONS`), as arguments; [] for a recording made another way.

    The recorder is not among the services: a replay records nothing.
    """
    system = recorded_system(metadata)
    if system.get("command") != "up":
        return []
    argv: list[str] = []
    for name, flag in RECORDED_UP_OPTIONS:
        value = system.get(name)
        if name == "services" and isinstance(value, str):
            value = ",".join(v.strip() for v in value.split(",")
                             if v.strip() and v.strip() != "recorder")
        if value not in (None, ""):
            argv += [flag, str(value)]
    return argv


class LocalSystem:
    """``sensorimotor up`` in a child process; a context manager.

    Attributes
    ----------
    endpoint : str
        The router's Zenoh endpoint.
    gateway_url : str
    namespace : str
    """

    def __init__(self, namespace: str, *, services: str | None = None,
                 models_dir: str | Path | None = None, record: str | Path | None = None,
                 extra_env: dict[str, str] | None = None,
                 up_options: Sequence[str] = ()) -> None:
        self.namespace = namespace
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.port = free_port()
        self.gateway_url = f"http://127.0.0.1:{self.port}"
        self._tmp = tempfile.TemporaryDirectory(prefix="sensorimotor-system-")
        self.models_dir = Path(models_dir) if models_dir else Path(self._tmp.name) / "models"
        self.log_path = Path(self._tmp.name) / "up.log"
        argv = ["up", "--zenoh-endpoint", self.endpoint, "--port", str(self.port),
                "--namespace", namespace, "--models-dir", str(self.models_dir),
                "--log-level", "WARNING"]
        if services:
            argv += ["--services", services]
        if record:
            argv += ["--record", str(record)]
        self._argv = argv + list(up_options)
        self._env = {**os.environ, **(extra_env or {})}
        self.process: subprocess.Popen | None = None

    def start(self) -> LocalSystem:
        with open(self.log_path, "w") as log:  # the child keeps its own copy of the fd
            self.process = subprocess.Popen(
                [sys.executable, "-m", "sensorimotor_services.cli.main", *self._argv],
                stdout=subprocess.PIPE, stderr=log, text=True, env=self._env)
        lines: queue.Queue[str | None] = queue.Queue()

        def pump() -> None:
            assert self.process is not None and self.process.stdout is not None
            for line in self.process.stdout:
                lines.put(line)
            lines.put(None)

        threading.Thread(target=pump, daemon=True, name="up-stdout").start()
        text = ""
        while BANNER_END not in text:
            try:
                line = lines.get(timeout=START_TIMEOUT)
            except queue.Empty:
                line = None
            if line is None:
                self.stop()
                raise SystemStartError(f"'sensorimotor {' '.join(self._argv)}' did not start:\n"
                                       + self.log_tail())
            text += line
        return self

    def log_tail(self, lines: int = 30) -> str:
        try:
            return "\n".join(self.log_path.read_text().splitlines()[-lines:])
        except OSError:
            return ""

    def stop(self) -> int | None:
        """SIGTERM ``up`` (it stops its children) and wait; SIGKILL it if it hangs."""
        process, self.process = self.process, None
        if process is None:
            return None
        if process.poll() is None:
            process.send_signal(signal.SIGTERM)
        try:
            return process.wait(STOP_TIMEOUT)
        except subprocess.TimeoutExpired:
            process.kill()
            return process.wait()

    def __enter__(self) -> LocalSystem:
        return self.start()

    def __exit__(self, *_exc) -> None:
        self.stop()
        self._tmp.cleanup()
