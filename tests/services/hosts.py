"""Test hosts: Linux network namespaces joined by veth links, made and removed by the tests.

Each :class:`Hosts` is a star: a hub host (the Zenoh router's) with one veth link to
every other host, on a /24 of its own (``10.<net>.<i>.0/24``: hub ``.1``, host ``.2``).
The namespaces have only their loopback and these links, so nothing they listen on or
connect to is outside them. Processes run in a host through ``ip netns exec``; a thread
of the test process enters a host with ``setns`` (network namespaces are per thread),
so the test can make HTTP requests from inside it.

Needs root and ``ip netns``; :func:`available` says whether this machine has them.
"""

from __future__ import annotations

import ctypes
import os
import subprocess
import sys
import uuid
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

CLONE_NEWNET = 0x40000000
_libc = ctypes.CDLL(None, use_errno=True)


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, timeout=30)


def available() -> bool:
    """Whether network namespaces can be made here (root and iproute2)."""
    if os.geteuid() != 0:
        return False
    probe = f"smprobe{uuid.uuid4().hex[:6]}"
    try:
        _ip("netns", "add", probe)
    except (OSError, subprocess.SubprocessError):
        return False
    _ip("netns", "del", probe)
    return True


def stop(process: subprocess.Popen, timeout: float = 20.0) -> int:
    """SIGTERM, then SIGKILL after ``timeout`` s; the exit code (for the teardown of
    processes run in a host, which must end whatever state the test left them in)."""
    if process.poll() is None:
        process.terminate()
    try:
        return process.wait(timeout)
    except subprocess.TimeoutExpired:
        process.kill()
        return process.wait()


def _enter(namespace: str) -> None:
    fd = os.open(f"/var/run/netns/{namespace}", os.O_RDONLY)
    try:
        if _libc.setns(fd, CLONE_NEWNET) != 0:
            errno = ctypes.get_errno()
            raise OSError(errno, f"setns into {namespace}: {os.strerror(errno)}")
    finally:
        os.close(fd)


@dataclass
class Hosts:
    """A hub host and ``names`` hosts, each linked to the hub by one veth pair."""

    names: tuple[str, ...]
    tag: str = field(default_factory=lambda: uuid.uuid4().hex[:5])
    net: int = 77
    _made: list[str] = field(default_factory=list)
    _threads: dict[str, ThreadPoolExecutor] = field(default_factory=dict)

    def ns(self, host: str) -> str:
        return f"sm{self.tag}{host[:3]}"

    def _veth(self, host: str, side: str) -> str:
        return f"sm{self.tag}{host[:3]}{side}"  # <= 15 characters

    def address(self, host: str, hub_side: bool = False) -> str:
        """The address of ``host`` on its link (or of the hub's end of that link)."""
        i = self.names.index(host) + 1
        return f"10.{self.net}.{i}.{1 if hub_side else 2}"

    def __enter__(self) -> Hosts:
        try:
            for host in ("hub", *self.names):
                _ip("netns", "add", self.ns(host))
                self._made.append(self.ns(host))
                _ip("-n", self.ns(host), "link", "set", "lo", "up")
            hub = self.ns("hub")
            for host in self.names:
                near, far = self._veth(host, "h"), self._veth(host, "x")
                _ip("link", "add", near, "type", "veth", "peer", "name", far)
                _ip("link", "set", near, "netns", hub)
                _ip("link", "set", far, "netns", self.ns(host))
                _ip("-n", hub, "addr", "add", f"{self.address(host, True)}/24", "dev", near)
                _ip("-n", self.ns(host), "addr", "add", f"{self.address(host)}/24", "dev", far)
                _ip("-n", hub, "link", "set", near, "up")
                _ip("-n", self.ns(host), "link", "set", far, "up")
        except BaseException:
            self.close()
            raise
        return self

    def set_link(self, host: str, up: bool) -> None:
        """Cut (``up=False``) or restore the link between ``host`` and the hub."""
        _ip("-n", self.ns(host), "link", "set", self._veth(host, "x"), "up" if up else "down")

    def popen(self, host: str, argv: list[str], **kwargs) -> subprocess.Popen:
        """``sensorimotor ARGV...`` run in ``host``."""
        return subprocess.Popen(["ip", "netns", "exec", self.ns(host), sys.executable, "-m",
                                 "sensorimotor_services.cli.main", *argv], **kwargs)

    def run_in(self, host: str, function, *args, **kwargs):
        """Call ``function`` on a thread that lives in ``host``'s network namespace."""
        if host not in self._threads:
            self._threads[host] = ThreadPoolExecutor(1, initializer=_enter,
                                                     initargs=(self.ns(host),))
        return self._threads[host].submit(function, *args, **kwargs).result()

    def close(self) -> None:
        for pool in self._threads.values():
            pool.shutdown(wait=True)
        self._threads.clear()
        for namespace in reversed(self._made):  # removing a namespace removes its veths
            subprocess.run(["ip", "netns", "del", namespace], capture_output=True, timeout=30)
        self._made.clear()

    def __exit__(self, *_exc) -> None:
        self.close()
