"""The router's way out (services/router.py): it ends at once after its close, and a close
that never returns does not keep it (run in a child process: the function exits)."""

from __future__ import annotations

import subprocess
import sys
import time

from sensorimotor_services import router

CHILD = """
import threading, sys
from sensorimotor_services import router

class Session:
    def close(self):
        print("closing", flush=True)
        if {hang}:
            threading.Event().wait()  # a close that never returns

router._close_and_leave(Session())
print("not reached", flush=True)
"""


def leave(hang: bool) -> tuple[subprocess.CompletedProcess, float]:
    started = time.monotonic()
    done = subprocess.run([sys.executable, "-c", CHILD.format(hang=hang)], capture_output=True,
                          text=True, timeout=4 * router.CLOSE_TIMEOUT)
    return done, time.monotonic() - started


def test_the_router_leaves_right_after_its_close_with_exit_0():
    done, took = leave(hang=False)
    assert (done.returncode, done.stdout) == (0, "closing\n"), done.stderr


def test_a_close_that_never_returns_ends_at_the_watchdog_with_exit_0():
    """(Without the watchdog the kernel's alarm would end it: exit -14, SIGALRM.)"""
    done, took = leave(hang=True)
    assert (done.returncode, done.stdout) == (0, "closing\n"), done.stderr
    assert took >= router.CLOSE_TIMEOUT
