"""Keeping up with a stream of frames, or dropping them explicitly: newest wins.

The Zenoh subscriber callback only puts the sample's bytes into a one-frame slot per
key (replacing a frame not yet taken counts as *dropped*); one worker thread takes the
newest frame and processes it. Nothing queues beyond one frame per key, so a service
slower than its camera sees the latest image with a bounded delay instead of an ever
growing backlog. Counters: received, processed, dropped, failed.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass

log = logging.getLogger("sensorimotor.service.frames")


@dataclass
class Frame:
    """One sample as it arrived: key, payload, arrival time (ns since the epoch)."""

    key: str
    payload: bytes
    received_ns: int


class NewestFrames:
    """A one-frame slot per key and a worker thread that processes the newest frames.

    Parameters
    ----------
    process : called on the worker thread with each :class:`Frame`; returns whether the
        frame counts as processed (False or an exception counts as failed).
    name : the worker thread's name.
    """

    def __init__(self, process: Callable[[Frame], bool], name: str = "frames") -> None:
        self._process = process
        self._slots: dict[str, Frame] = {}
        self._order: list[str] = []
        self._cond = threading.Condition()
        self._stop = False
        self._paused = True
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self.received = self.processed = self.dropped = self.failed = 0

    def start(self, paused: bool = False) -> None:
        """Start the worker; while paused (e.g. untrained) frames wait in their slots, the
        newest replacing the older (dropped), and are processed once resumed."""
        self._paused = paused
        self._thread.start()

    def resume(self) -> None:
        with self._cond:
            self._paused = False
            self._cond.notify_all()

    def offer(self, frame: Frame) -> None:
        """Put ``frame`` in its key's slot (on Zenoh's thread: no work here)."""
        with self._cond:
            self.received += 1
            if frame.key in self._slots:
                self.dropped += 1
            else:
                self._order.append(frame.key)
            self._slots[frame.key] = frame
            self._cond.notify()

    def counters(self) -> dict[str, int]:
        with self._cond:
            return {"received": self.received, "processed": self.processed,
                    "dropped": self.dropped, "failed": self.failed}

    def stop(self, timeout: float = 5.0) -> None:
        with self._cond:
            self._stop = True
            self._cond.notify_all()
        if self._thread.is_alive():
            self._thread.join(timeout)

    def _take(self) -> Frame | None:
        with self._cond:
            self._cond.wait_for(lambda: self._stop or (self._order and not self._paused))
            if self._stop:
                return None
            key = self._order.pop(0)
            return self._slots.pop(key)

    def _run(self) -> None:
        while (frame := self._take()) is not None:
            try:
                ok = bool(self._process(frame))
            except Exception:  # a bug in processing: log it, count it, keep the worker
                log.exception("processing a frame of %s failed", frame.key)
                ok = False
            with self._cond:
                if ok:
                    self.processed += 1
                else:
                    self.failed += 1
