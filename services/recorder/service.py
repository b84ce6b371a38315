"""The recorder: every sample published under the namespace, into an MCAP file.

It subscribes to ``<ns>/**``, which takes in every published stream and, because
each service publishes its query/reply exchanges on ``<ns>/exchange/...`` (and the
gateway its HTTP exchanges on ``<ns>/gateway/http``), every exchange as well. The
subscriber callback only queues the sample (:class:`~.sink.RecordingSink`); one
writer thread writes them, flushing at least every second. SIGINT/SIGTERM stop the
service through the base: the subscriber is withdrawn, everything queued is
written and the file is finished (summary and footer).

Metadata records: ``sensorimotor`` (version, start time, host), ``configuration``
(namespace, Zenoh endpoints, recorder options and, from ``sensorimotor up``, the
system's settings), and ``models`` (name -> content hash), asked from the PSOM
server once it is alive (in each part of a rotated recording).
"""

from __future__ import annotations

import platform
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import zenoh

from sensorimotor import __version__
from sensorimotor.recording import RecordingWriter, Rotation, WriterOptions
from sensorimotor.recording.errors import RecordingError
from sensorimotor.recording.writer import Compression
from sensorimotor.service.base import Service, ServiceOptions
from sensorimotor.service.client import AliveServices, query
from sensorimotor.service.config import ZenohSettings
from sensorimotor.service.errors import ServiceError
from sensorimotor_services.recorder.plan import RECORDER_ORIGIN
from sensorimotor_services.recorder.sink import Received, RecordingSink
from sensorimotor_services.recorder.topics import topic_schemas

PSOM_SERVICE = "psom"
"""Selector parameter of the recorder's own queries (replay leaves those exchanges out)."""


@dataclass(frozen=True)
class RecorderSettings:
    """What and how to record.

    Attributes
    ----------
    path : Path
        The MCAP file (with rotation: the base name of its parts).
    flush_interval : float
        Longest time (s) a received message stays in memory.
    rotate_bytes, rotate_seconds : int, float or None
        Start a new part at this size or span.
    compression : {"zstd", "lz4", "none"}
    models_wait : float
        Seconds to wait for the PSOM server to ask its models' hashes (0: do not ask).
    drain_quiet, drain_limit : float
        On stop, keep receiving until no sample published before the stop arrived for
        ``drain_quiet`` s (at most ``drain_limit`` s), so that samples already on their
        way are not lost; samples published after the stop are not recorded (streams
        that never pause would otherwise keep the recording going to ``drain_limit``).
    system : dict
        Configuration of the whole system, stored in the ``configuration`` record.
    overwrite : bool
        Replace an existing file of the name (default: refuse to start).
    """

    path: Path
    flush_interval: float = 0.5
    rotate_bytes: int | None = None
    rotate_seconds: float | None = None
    compression: str = "zstd"
    models_wait: float = 30.0
    drain_quiet: float = 0.5
    drain_limit: float = 5.0
    system: dict[str, Any] = field(default_factory=dict)
    overwrite: bool = False

    def writer_options(self) -> WriterOptions:
        rotation = (Rotation(self.rotate_bytes, self.rotate_seconds)
                    if self.rotate_bytes or self.rotate_seconds else None)
        return WriterOptions(flush_interval=self.flush_interval, rotation=rotation,
                             compression=Compression[self.compression.upper()],
                             overwrite=self.overwrite)


def stated_publish_time(_topic: str, message: dict) -> int | None:
    """An exchange's reply time: the service publishes it as it replies.

    Used only when the sample carries no Zenoh timestamp (publishers without
    ``timestamping`` enabled).
    """
    stamp = message.get("reply_time")
    if isinstance(stamp, dict):
        sec, nsec = stamp.get("sec"), stamp.get("nsec")
        if isinstance(sec, int) and isinstance(nsec, int):
            return sec * 1_000_000_000 + nsec
    return None


class Recorder(Service):
    """Service ``recorder``; see the module documentation."""

    one_per_namespace = False  # two recorders of one namespace are two files: legitimate

    name = "recorder"

    def __init__(self, zenoh_settings: ZenohSettings, settings: RecorderSettings,
                 options: ServiceOptions | None = None) -> None:
        super().__init__(zenoh_settings, options)
        self.settings = settings
        self.sink: RecordingSink | None = None
        self._subscriber: Any = None
        self._models_thread: threading.Thread | None = None
        self._quit_models = threading.Event()
        self._last_sample = time.monotonic()
        self._stop_ns: int | None = None  # wall clock of the stop; later samples are left out
        # Callbacks still running on Zenoh's threads: undeclaring the subscriber does not wait
        # for them, so the stop does before it closes the sink.
        self._in_callbacks = 0
        self._callbacks_done = threading.Condition()
        self._run_stop: threading.Event | None = None
        self.paths: list[Path] = []

    def describe(self) -> str:
        return f"recording {self.keys.everything()} to {self.settings.path}"

    def run(self, stop: threading.Event | None = None) -> int:
        """Serve as every service does, and stop by itself once writing fails (the error is
        raised when the file is finished: ``sensorimotor`` exits 2 saying why)."""
        self._run_stop = stop = stop or threading.Event()
        return super().run(stop)

    def setup(self) -> None:
        try:
            writer = RecordingWriter(self.settings.path, schemas=topic_schemas(self.keys),
                                     metadata=self._metadata(),
                                     options=self.settings.writer_options(),
                                     publish_time_of=stated_publish_time)
        except OSError as exc:  # e.g. a full disk: no file name in the error to show
            raise RecordingError(f"cannot use {self.settings.path}: "
                                 f"{exc.strerror or exc}") from exc
        self.sink = RecordingSink(writer, on_failure=self._on_write_failure)
        self._subscriber = self.session.declare_subscriber(self.keys.everything(),
                                                           self._on_sample)
        if self.settings.models_wait > 0:
            self._models_thread = threading.Thread(target=self._ask_models, daemon=True,
                                                   name="recorder-models")
            self._models_thread.start()

    def teardown(self) -> None:
        self._quit_models.set()
        self._stop_ns = time.time_ns()
        self._drain()
        if self._subscriber is not None:
            self._subscriber.undeclare()
            self._subscriber = None
        with self._callbacks_done:
            if not self._callbacks_done.wait_for(lambda: self._in_callbacks == 0, 5.0):
                self.log.warning("a sample still being received at the stop is not recorded")
        if self._models_thread is not None:
            self._models_thread.join(5.0)
        if self.sink is not None:
            sink, self.sink = self.sink, None
            sink.close()
            self.paths = list(sink.writer.paths)
            self.log.info("recorder wrote %d messages to %s", sink.written,
                          ", ".join(map(str, self.paths)))

    def _on_write_failure(self, error: BaseException) -> None:
        """Nothing more can be recorded: stop rather than look alive while losing it all
        (``up`` then sees the recorder exit and says so)."""
        if self._run_stop is not None:
            self._run_stop.set()

    def _drain(self) -> None:
        """Keep the subscriber until the samples already sent have arrived (quiet period)."""
        started = time.monotonic()
        quiet, limit = self.settings.drain_quiet, self.settings.drain_limit
        while self._subscriber is not None and time.monotonic() - started < limit:
            idle = time.monotonic() - self._last_sample
            if idle >= quiet:
                return
            time.sleep(quiet - idle)  # re-check: a sample may have come in meanwhile

    # -- on Zenoh's thread: copy out and queue, nothing else -------------------------------
    def _on_sample(self, sample: zenoh.Sample) -> None:
        with self._callbacks_done:
            self._in_callbacks += 1
        try:
            self._receive(sample)
        finally:
            with self._callbacks_done:
                self._in_callbacks -= 1
                if self._in_callbacks == 0:
                    self._callbacks_done.notify_all()

    def _receive(self, sample: zenoh.Sample) -> None:
        now = time.time_ns()
        stamp = sample.timestamp
        stamp_ns = stamp.get_time_as_ntp64().as_nanos() if stamp is not None else None
        stop = self._stop_ns
        if stop is not None and stamp_ns is not None and stamp_ns > stop:
            return  # published after the stop: neither recorded nor a reason to drain on
        self._last_sample = time.monotonic()
        sink = self.sink
        if sample.kind != zenoh.SampleKind.PUT or sink is None:
            return
        sink.put(Received(str(sample.key_expr), sample.payload.to_bytes(),
                          str(sample.encoding), now, stamp_ns))

    # -- metadata ---------------------------------------------------------------------------
    def _metadata(self) -> dict[str, dict[str, Any]]:
        s = self.zenoh_settings
        options = asdict(self.settings)
        options["path"] = str(self.settings.path)
        system = options.pop("system")
        return {
            "sensorimotor": {"version": __version__, "python": platform.python_version(),
                             "host": platform.node(),
                             "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")},
            "configuration": {"namespace": s.namespace, "mode": s.mode,
                              "connect": list(s.connect), "listen": list(s.listen_endpoints()),
                              "recorder": options, "system": system},
        }

    def _ask_models(self) -> None:
        """Once the PSOM server is alive, record its models' content hashes."""
        try:
            deadline = time.monotonic() + self.settings.models_wait
            with AliveServices(self.session, self.keys) as alive:
                while not alive.wait_for([PSOM_SERVICE], 0.1):
                    if self._quit_models.is_set() or time.monotonic() > deadline:
                        return
            # The parameter marks the exchange as the recorder's own, which replay skips.
            reply = query(self.session, f"{self.keys.psom_models()}?{RECORDER_ORIGIN}",
                          timeout=5.0)
        except (ServiceError, zenoh.ZError) as exc:
            self.log.warning("recorder: could not ask the PSOM server for its models: %s", exc)
            return
        models = {m["name"]: m["content_hash"] for m in reply.get("models", [])}
        if self.sink is not None and not self._quit_models.is_set():
            self.sink.put_metadata("models", models)
