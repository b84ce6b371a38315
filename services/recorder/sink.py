"""The recorder's write path: an unbounded queue in front of one writer thread.

Zenoh delivers samples on its own threads, and a callback that blocks stalls the
dispatcher (a known Zenoh pitfall), so :meth:`RecordingSink.put` only appends
to a :class:`queue.SimpleQueue` and returns; nothing is ever dropped there. The
writer thread drains the queue into a :class:`~sensorimotor.recording.RecordingWriter`,
and while idle it flushes the open chunk once it is ``flush_interval`` old, so a
SIGKILL loses at most the last interval. :meth:`RecordingSink.close` writes every
queued message before finishing the file.
"""

from __future__ import annotations

import logging
import queue
import threading
from collections.abc import Callable
from dataclasses import dataclass

from sensorimotor.recording import RecordingWriter
from sensorimotor.recording.errors import RecordingError

log = logging.getLogger(__name__)

_STOP = object()


@dataclass(frozen=True)
class Received:
    """One sample as the subscriber callback got it."""

    topic: str
    payload: bytes
    encoding: str
    log_time: int
    publish_time: int | None


@dataclass(frozen=True)
class _Metadata:
    name: str
    data: dict


class RecordingSink:
    """Queue + writer thread around a :class:`RecordingWriter` (which it closes).

    Parameters
    ----------
    writer : RecordingWriter
    idle_poll : float
        Seconds the writer thread waits for a message before checking the flush timer.
    on_failure : callable, optional
        Called (on the writer thread) with the error once writing failed (disk full, file
        too large): nothing more can be written, so the recorder should stop and say so.
    """

    def __init__(self, writer: RecordingWriter, *, idle_poll: float = 0.1,
                 on_failure: Callable[[BaseException], None] | None = None) -> None:
        self.writer = writer
        self._on_failure = on_failure
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._idle_poll = min(idle_poll, writer.options.flush_interval / 4)
        self._thread = threading.Thread(target=self._run, name="recorder-writer", daemon=True)
        self.written = 0
        self.failure: BaseException | None = None
        self._closed = threading.Event()
        self._thread.start()

    def put(self, item: Received) -> None:
        """Queue one message (never blocks; safe from any thread); after a write failure
        nothing is queued (it could never be written: the queue would only grow)."""
        if self.failure is None:
            self._queue.put(item)

    def put_metadata(self, name: str, data: dict) -> None:
        """Queue a metadata record (written between messages, repeated in later parts)."""
        self._queue.put(_Metadata(name, dict(data)))

    @property
    def queued(self) -> int:
        """Messages received but not yet handed to the writer."""
        return self._queue.qsize()

    def close(self, timeout: float | None = 30.0) -> None:
        """Write everything queued, finish the file and stop the thread."""
        if not self._closed.is_set():
            self._queue.put(_STOP)
            self._thread.join(timeout)
            if self._thread.is_alive():
                raise RecordingError(
                    f"the recorder's writer did not finish {self.writer.path} within "
                    f"{timeout} s ({self._queue.qsize()} messages still queued)")
        if self.failure is not None:
            raise RecordingError(f"recording to {self.writer.path} failed: "
                                 f"{self.failure}") from self.failure

    def _run(self) -> None:
        try:
            while True:
                try:
                    item = self._queue.get(timeout=self._idle_poll)
                except queue.Empty:
                    self.writer.poll()
                    continue
                if item is _STOP:
                    break
                if isinstance(item, _Metadata):
                    self.writer.add_metadata(item.name, item.data)
                else:
                    self._write(item)
        except (OSError, RecordingError) as exc:  # disk full, closed file: report at close
            self.failure = exc
            log.error("recorder: writing %s failed: %s", self.writer.path, exc)
            if self._on_failure is not None:
                self._on_failure(exc)
        finally:
            try:
                self.writer.close()
            except OSError as exc:
                self.failure = self.failure or exc
            self._closed.set()

    def _write(self, item: Received) -> None:
        self.writer.write(item.topic, item.payload, log_time=item.log_time,
                          publish_time=item.publish_time, encoding=item.encoding)
        self.written += 1
