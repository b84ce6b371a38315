"""What the service benchmarks share: the system under test on loopback, latency figures.

:class:`LoopbackSystem` starts the router and services as ``sensorimotor serve``
processes on free loopback ports in a namespace of their own (like ``sensorimotor up``;
each ends if the bench dies), :func:`latency_ms` turns latencies into rounded
percentiles, and :func:`closed_loop` keeps a fixed number of requests in flight.
"""

from __future__ import annotations

import asyncio
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
import uuid
from collections.abc import Awaitable, Callable, Iterable, Sequence
from pathlib import Path

import numpy as np

from sensorimotor_services.common import PARENT_ENV


def free_port() -> int:
    """A TCP port free on 127.0.0.1 now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def log(bench: str, text: str) -> None:
    """A progress line of benchmark ``bench`` on stderr."""
    print(f"bench {bench}: {text}", file=sys.stderr, flush=True)


class LoopbackSystem:
    """Router and services as processes on free loopback ports, in a fresh namespace.

    Parameters
    ----------
    prefix : the namespace's and the temporary directory's prefix (e.g. ``bench``).
    """

    def __init__(self, prefix: str) -> None:
        self.namespace = f"{prefix}-{uuid.uuid4().hex[:8]}"
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.url = f"http://127.0.0.1:{free_port()}"
        self.tmp = tempfile.TemporaryDirectory(prefix=f"sensorimotor-{prefix}-")
        self.processes: dict[str, subprocess.Popen] = {}

    @property
    def models_dir(self) -> Path:
        """Where the PSOM server started here keeps its models (temporary)."""
        return Path(self.tmp.name) / "models"

    @property
    def http_port(self) -> str:
        return self.url.rsplit(":", 1)[1]

    def spawn(self, name: str, *argv: str) -> None:
        """Start ``sensorimotor serve NAME ARGV`` in the namespace (it ends if we die)."""
        self.processes[name] = subprocess.Popen(
            [sys.executable, "-m", "sensorimotor_services.cli.main", "serve", name, *argv,
             "--namespace", self.namespace, "--log-level", "WARNING"],
            env={**os.environ, PARENT_ENV: str(os.getpid())})

    def start_router(self, timeout: float = 30.0) -> None:
        """Start the router and wait until it accepts connections.

        Raises
        ------
        OSError
            It does not listen within ``timeout`` seconds, or it ended.
        """
        self.spawn("router", "--listen", self.endpoint)
        port = int(self.endpoint.rsplit(":", 1)[1])
        deadline = time.monotonic() + timeout
        while True:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
                return
            except OSError:
                if time.monotonic() > deadline or self.processes["router"].poll() is not None:
                    raise
                time.sleep(0.02)  # polling a port: nothing to wait on

    def stop(self, name: str) -> int:
        """SIGTERM (an orderly stop), SIGKILL after 30 s; the exit code."""
        process = self.processes.pop(name)
        process.send_signal(signal.SIGTERM)
        try:
            return process.wait(30)
        except subprocess.TimeoutExpired:
            process.kill()
            return process.wait()

    def close(self, order: Iterable[str]) -> None:
        """Stop those of ``order`` still running, in that order; remove the temporary files."""
        for name in [n for n in order if n in self.processes]:
            self.stop(name)
        self.tmp.cleanup()


def latency_ms(seconds: Sequence[float], fields: Sequence[str]) -> dict[str, float | None]:
    """``<field>_ms`` for each of ``fields`` (``p50``, ``p99``, ``mean``, ``max``) of the
    latencies ``seconds`` (n,), in ms rounded to µs; None where there is none."""
    if not len(seconds):
        return {f"{f}_ms": None for f in fields}
    ms = np.asarray(seconds) * 1e3
    value = {"p50": lambda: np.percentile(ms, 50), "p99": lambda: np.percentile(ms, 99),
             "mean": ms.mean, "max": ms.max}
    return {f"{f}_ms": round(float(value[f]()), 3) for f in fields}


async def closed_loop(send: Callable[[int], Awaitable[bool]], duration: float,
                      concurrency: int) -> tuple[list[float], int, float]:
    """Keep ``concurrency`` requests in flight for ``duration`` seconds.

    ``send(i)`` sends request ``i`` (worker ``k`` sends ``k, k + concurrency, ...``) and
    says whether it succeeded; exceptions are the caller's to turn into False. Returns the
    latencies of the successes (s), the failures, and the seconds it took.
    """
    end = time.perf_counter() + duration
    times: list[float] = []
    errors = 0

    async def worker(offset: int) -> None:
        nonlocal errors
        for i in range(offset, 1 << 62, concurrency):
            if time.perf_counter() >= end:
                return
            started = time.perf_counter()
            if await send(i):
                times.append(time.perf_counter() - started)
            else:
                errors += 1

    started = time.perf_counter()
    await asyncio.gather(*(worker(k) for k in range(concurrency)))
    return times, errors, time.perf_counter() - started
