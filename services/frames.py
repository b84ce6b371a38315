"""Keeping up with a stream of frames, or dropping them explicitly: newest wins.

The Zenoh subscriber callback only puts the sample's bytes into a one-frame slot per
key (replacing a frame not yet taken counts as *dropped*); one worker thread takes the
newest frame and processes it. Nothing queues beyond one frame per key, so a service
slower than its camera sees the latest image with a bounded delay instead of an ever
growing backlog. Counters: received, processed, dropped, failed.

:class:`FrameStream` is the rest of a frame-processing service's plumbing around it: the
camera subscriptions, the JSON output publishers, the latest reply per camera and the
teardown; :class:`FrameStreamService` stops and releases it with the service (the vision
and attention services are such services).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import zenoh

from sensorimotor.service import messages
from sensorimotor.service.base import Service
from sensorimotor.service.errors import InvalidMessageError, NotFoundError
from sensorimotor.service.keys import Keys
from sensorimotor_services.sensor_messages import loads_frame

log = logging.getLogger("sensorimotor.service.frames")
JSON = zenoh.Encoding.APPLICATION_JSON


def camera_list(text: str) -> list[str]:
    """The cameras of a comma-separated setting (blanks dropped)."""
    return [c.strip() for c in text.split(",") if c.strip()]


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
        newest replacing the older (dropped), and are processed once resumed.

        The worker is created paused; ``paused=True`` keeps it so, and never undoes a
        :meth:`resume` that came first (a model loaded from the cache while the subscribers
        were still being declared)."""
        if not paused:
            self.resume()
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

    @property
    def stopping(self) -> bool:
        return self._stop

    def stop(self, timeout: float = 5.0) -> None:
        """End the worker, waiting up to ``timeout`` s for the frame it is processing.

        A frame may take longer (the attention service asks the PSOM server for up to 2 s +
        ``posture_timeout_s``); such a worker is left to the service's close: closing the
        session ends its pending query within a millisecond (ServiceUnavailableError, measured),
        and :meth:`FrameStream.publish` is a no-op by then.
        """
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


class FrameStream:
    """Camera images in through :class:`NewestFrames`, JSON documents out, latest kept.

    Parameters
    ----------
    process : called on the worker thread with each :class:`Frame` (see :class:`NewestFrames`).
    name : the worker thread's name.
    on_frame : called on Zenoh's thread before each arriving frame is offered (e.g. to
        start training a model on the first frame); must be cheap.
    """

    def __init__(self, process: Callable[[Frame], bool], name: str,
                 on_frame: Callable[[], None] | None = None) -> None:
        self.frames = NewestFrames(process, name=name)
        self._on_frame = on_frame
        self._session: zenoh.Session | None = None
        self._latest: dict[str, dict[str, Any]] = {}
        self._lock = threading.Lock()
        self._subscribers: list[Any] = []
        self._outputs: dict[str, zenoh.Publisher] = {}

    def start(self, session: zenoh.Session, image_keys: Iterable[str]) -> None:
        """Subscribe to ``image_keys`` and start the worker paused (:meth:`resume` it)."""
        self._session = session
        for key in image_keys:
            self._subscribers.append(session.declare_subscriber(key, self._on_sample))
        self.frames.start(paused=True)

    def resume(self) -> None:
        self.frames.resume()

    def counters(self) -> dict[str, int]:
        return self.frames.counters()

    def counters_with_current(self) -> dict[str, int]:
        """The counters as a message about the frame being processed reports them (it
        counts itself as processed)."""
        counters = self.frames.counters()
        counters["processed"] += 1
        return counters

    def publish(self, key: str, document: dict[str, Any]) -> None:
        """Put ``document`` as JSON on ``key`` (reliable, blocking; declared on first use).

        Nothing once the stream stops: a frame still being processed then (attention's can
        take seconds) would otherwise publish on a closed session."""
        if self.frames.stopping:
            return
        publisher = self._outputs.get(key)
        if publisher is None:
            if self._session is None:
                raise RuntimeError("FrameStream.publish before start")
            publisher = self._session.declare_publisher(
                key, encoding=JSON, congestion_control=zenoh.CongestionControl.BLOCK,
                reliability=zenoh.Reliability.RELIABLE)
            self._outputs[key] = publisher
        publisher.put(messages.dumps(document), encoding=JSON)

    def keep(self, camera: str, reply: dict[str, Any]) -> None:
        """Remember ``reply`` as the latest of ``camera``."""
        with self._lock:
            self._latest[camera] = reply

    def latest(self, camera: str) -> dict[str, Any] | None:
        """The latest reply of ``camera``, or None when none was processed yet."""
        with self._lock:
            return self._latest.get(camera)

    def stop(self) -> None:
        """End the worker (from the service's ``interrupt``)."""
        self.frames.stop()

    def close(self) -> None:
        """Undeclare the subscribers and publishers (from the service's ``teardown``)."""
        for entity in (*self._subscribers, *self._outputs.values()):
            entity.undeclare()
        self._subscribers.clear()
        self._outputs.clear()

    def _on_sample(self, sample: zenoh.Sample) -> None:
        """On Zenoh's thread: into the camera's slot, nothing else."""
        if self._on_frame is not None:
            self._on_frame()
        self.frames.offer(Frame(str(sample.key_expr), sample.payload.to_bytes(),
                                time.time_ns()))


def camera_image(frame: Frame, keys: Keys) -> dict[str, Any]:
    """The frame's camera-image message, validated, of the camera its key names.

    The key (``<ns>/camera/<camera>/image``) decides the camera: results go out under it
    and subscribers route on it, so a message naming another camera is refused rather than
    published under a camera that never sent it.

    Raises
    ------
    ServiceError
        Not JSON, not a camera-image (see ``loads_frame`` and ``messages.validate``), or
        its ``camera`` is not the key's.
    """
    message = messages.validate("camera-image", loads_frame(frame.payload))
    camera = keys.camera_of_key(frame.key, "camera")
    if message["camera"] != camera:
        raise InvalidMessageError(f"the image names camera {message['camera']!r} but came on "
                                  f"{frame.key}, the key of camera {camera!r}", where="camera")
    return message


class FrameStreamService(Service):
    """A service processing a :class:`FrameStream` (``self.stream``, made by the subclass):
    its worker ends first when the service stops, its declarations at teardown."""

    stream: FrameStream

    def interrupt(self) -> None:
        self.stream.stop()

    def teardown(self) -> None:
        self.stream.close()

    def watched_cameras(self) -> list[str]:
        """The cameras of the ``cameras`` setting; none named means every one (``*``)."""
        return camera_list(self.settings.cameras) or ["*"]

    def no_result(self, camera: str, what: str) -> NotFoundError:
        """The 404 of ``latest`` for a camera with no result: one it does not watch is named
        as such, with the ones it does (not "not processed yet", which never ends)."""
        watched = self.watched_cameras()
        if "*" in watched or camera in watched:
            return NotFoundError(f"no {what} of camera {camera!r} processed yet (frames: "
                                 f"{self.stream.counters()})", where="camera")
        return NotFoundError(f"{self.name} watches no camera named {camera!r}; it watches: "
                             f"{', '.join(watched)}", where="camera")
