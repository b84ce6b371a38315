"""Write messages to MCAP files that the ``mcap`` tools and Foxglove open.

One channel per key expression (topic), with the JSON Schema of its messages
(schema encoding ``jsonschema``, message encoding ``json``); each message keeps
its log time (when the recorder got it) and its publish time. Metadata records
(sensorimotor version, models' content hashes, configuration) open every file.

Durability: the ``mcap`` writer keeps the open chunk in memory, so this writer
closes the chunk and flushes the file at least every ``flush_interval`` seconds
(:meth:`RecordingWriter.poll` is meant to be called while idle). A process killed
with SIGKILL therefore loses at most the last interval; the complete chunks
before it are read by :class:`sensorimotor.recording.reader.McapScan` and copied to
a complete file by :func:`sensorimotor.recording.recovery.recover`.

Rotation: with :class:`Rotation`, the files are ``<stem>_0000<suffix>``,
``<stem>_0001<suffix>``, ...; the message that would overflow a file is the first
one of the next file, so consecutive files leave no gap. Sequence numbers count
per topic across files, so a gap would show.
"""

from __future__ import annotations

import base64
import contextlib
import glob
import json
import numbers
import os
import re
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import IO, Any

from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

from sensorimotor import __version__, strict_json
from sensorimotor.recording.errors import (
    InvalidMessageError,
    InvalidMetadataError,
    InvalidRecordingOptionError,
    WriterClosedError,
)
from sensorimotor.recording.schemas import ANY_OBJECT, RAW_PAYLOAD, MessageSchema, SchemaResolver

LIBRARY = f"sensorimotor/{__version__}; {LIBRARY_IDENTIFIER}"
STAMP_LIMIT = 2**64
"""MCAP time stamps are unsigned 64-bit nanoseconds: [0, 2**64)."""


class Compression(Enum):
    """Chunk compression (zstd is what the ``mcap`` CLI writes by default)."""

    NONE = CompressionType.NONE
    LZ4 = CompressionType.LZ4
    ZSTD = CompressionType.ZSTD


@dataclass(frozen=True)
class Rotation:
    """Start a new file when the current one reaches ``max_bytes`` or spans ``max_duration`` s.

    Either limit may be ``None``; the duration is measured in log time. A part's size is
    judged before its summary is written, from the compression seen so far: parts come out
    within a few percent of ``max_bytes`` (the first ones, before any compression was seen,
    smaller).
    """

    max_bytes: int | None = None
    max_duration: float | None = None

    def __post_init__(self) -> None:
        if self.max_bytes is None and self.max_duration is None:
            raise InvalidRecordingOptionError("Rotation needs max_bytes or max_duration")
        if self.max_bytes is not None and self.max_bytes < 1024:
            raise InvalidRecordingOptionError(
                f"Rotation.max_bytes={self.max_bytes}: use at least 1024 bytes")
        if self.max_duration is not None and not self.max_duration > 0:
            raise InvalidRecordingOptionError(
                f"Rotation.max_duration={self.max_duration}: must be > 0 seconds")


@dataclass(frozen=True)
class WriterOptions:
    """How a :class:`RecordingWriter` writes.

    Attributes
    ----------
    flush_interval : float
        Longest time (s) a message may stay in the open chunk (in memory).
    chunk_size : int
        Chunk size (bytes of uncompressed records) at which a chunk closes anyway.
    compression : Compression
    rotation : Rotation or None
    fsync : bool
        Also ``os.fsync`` at every flush (survives power loss, not only SIGKILL).
    overwrite : bool
        Replace an existing file of the recording's name (without rotation). By default an
        existing file is refused: a restarted recorder must not wipe what it recorded.
    """

    flush_interval: float = 1.0
    chunk_size: int = 1 << 20
    compression: Compression = Compression.ZSTD
    rotation: Rotation | None = None
    fsync: bool = False
    overwrite: bool = False

    def __post_init__(self) -> None:
        if not 0 < self.flush_interval <= 60:
            raise InvalidRecordingOptionError(
                f"flush_interval={self.flush_interval}: must be in (0, 60] seconds")
        if self.chunk_size < 1024:
            raise InvalidRecordingOptionError(f"chunk_size={self.chunk_size}: use >= 1024")


def time_msg(ns: int) -> dict[str, int]:
    """Nanoseconds since the epoch as the ``{sec, nsec}`` object Foxglove reads as a time."""
    sec, nsec = divmod(int(ns), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def rotated_path(path: Path, index: int) -> Path:
    """Name of part ``index`` of a rotated recording ``path``."""
    return path.with_name(f"{path.stem}_{index:04d}{path.suffix or '.mcap'}")


def rotated_parts(path: Path) -> list[Path]:
    """The parts of a rotated recording ``path`` there are now, in order (part 10000 and
    later have five or more digits)."""
    suffix = path.suffix or ".mcap"
    pattern = re.compile(rf"{re.escape(path.stem)}_(\d{{4,}}){re.escape(suffix)}")
    # escaped: a name holding [, * or ? is a name, not a pattern (run[1] found no parts)
    candidates = path.parent.glob(f"{glob.escape(path.stem)}_*{glob.escape(suffix)}")
    found = [(int(m.group(1)), p) for p in candidates if (m := pattern.fullmatch(p.name))]
    return [p for _, p in sorted(found)]


def _refuse_name_clash(path: Path, rotating: bool) -> None:
    """Refuse to start where readers could not tell this recording from another: parts
    of an earlier rotated one of the name (read as one recording with new parts, hidden by
    a new plain file), or, when rotating, a plain file of the name (readers take it first,
    so the new parts could not be found by name)."""
    earlier = rotated_parts(path)
    if earlier:
        names = ", ".join(p.name for p in earlier[:3]) + (" ..." if len(earlier) > 3 else "")
        clash = ("they would be read as one recording with this one" if rotating else
                 "a file of that name would hide them from readers")
        raise InvalidRecordingOptionError(
            f"{path.parent} already holds parts of a recording named {path.name} ({names}); "
            f"{clash}: move them or choose another name")
    if rotating and path.exists():
        raise InvalidRecordingOptionError(
            f"{path} exists: readers take it for the name before any rotated parts "
            f"{path.stem}_NNNN{path.suffix or '.mcap'}, so this recording could not be found "
            "by name; move it or choose another name")


CHUNK_INDEX_BYTES = 120
"""About what one chunk adds to the summary (its index entry, message index offsets)."""


class _File:
    """One open MCAP file: its stream, writer and channel/schema ids."""

    def __init__(self, path: Path, options: WriterOptions) -> None:
        self.path = path
        path.parent.mkdir(parents=True, exist_ok=True)
        self.stream: IO[bytes] = open(path, "wb")  # closed in finish() or discard()
        try:
            self.writer = Writer(self.stream, chunk_size=options.chunk_size,
                                 compression=options.compression.value)
            self.writer.start(profile="", library=LIBRARY)
        except BaseException:
            self.discard()
            raise
        self.schema_ids: dict[str, int] = {}
        self.channel_ids: dict[tuple[str, str], int] = {}
        self.first_log_time: int | None = None
        self.messages = 0
        self.start_bytes = self.stream.tell()
        self.raw_written = 0
        """Uncompressed bytes of the messages already in written chunks."""
        self.summary_bytes = 200
        """What the summary at the end will add (schemas and channels repeated, an index
        entry per chunk, statistics), estimated as records are written."""

    def chunk_written(self, raw: int) -> None:
        """``raw`` uncompressed message bytes went out in a chunk (its index entry will
        be in the summary)."""
        self.raw_written += raw
        self.summary_bytes += CHUNK_INDEX_BYTES

    def ratio(self, default: float = 1.0) -> float:
        """Compressed over uncompressed message bytes so far (``default`` before the first
        chunk: 1, or the previous part's ratio)."""
        if self.raw_written <= 0:
            return default
        return max(self.stream.tell() - self.start_bytes, 1) / self.raw_written

    def channel(self, topic: str, schema: MessageSchema) -> int:
        key = (topic, schema.name)
        if key not in self.channel_ids:
            if schema.name not in self.schema_ids:
                self.schema_ids[schema.name] = self.writer.register_schema(
                    schema.name, SchemaEncoding.JSONSchema, schema.encoded())
                self.summary_bytes += len(schema.encoded()) + len(schema.name) + 40
            self.channel_ids[key] = self.writer.register_channel(
                topic, MessageEncoding.JSON, self.schema_ids[schema.name])
            self.summary_bytes += len(topic) + 80
        return self.channel_ids[key]

    def finish(self) -> None:
        self.writer.finish()
        self.stream.close()

    def discard(self) -> None:
        """Close the stream without finishing the file, and remove the file (a failed start
        must leave no footer-less file that the retry would refuse to overwrite)."""
        with contextlib.suppress(OSError):  # the error being handled is the one to report
            self.stream.close()
        with contextlib.suppress(OSError):
            self.path.unlink(missing_ok=True)


class RecordingWriter:
    """Append messages to an MCAP recording (one writer thread; not thread-safe).

    Parameters
    ----------
    path : str or Path
        The file, or with rotation the name its parts derive from.
    schemas : callable, optional
        ``topic -> MessageSchema | None``; topics without one get ``sensorimotor.AnyObject``.
    metadata : mapping, optional
        ``name -> {key: value}`` records opening every file (non-string values are JSON).
    options : WriterOptions
    clock : callable
        Monotonic clock (s) deciding when to flush; injectable for tests.
    publish_time_of : callable, optional
        ``(topic, message) -> ns | None``: the publish time a message states (used when
        :meth:`write` is given none), e.g. an exchange's reply time. A stated time that is
        no valid time stamp (not an integer in [0, 2**64)) counts as none: the log time.

    Raises
    ------
    InvalidMetadataError
        A metadata value is not JSON-serialisable (or not UTF-8 text); checked before any
        file is made.
    InvalidRecordingOptionError
        The file (or rotated parts of the name) exists; see :class:`WriterOptions`.

    A constructor that fails leaves no file behind (nor an open one).
    """

    def __init__(self, path: str | Path, *, schemas: SchemaResolver | None = None,
                 metadata: Mapping[str, Mapping[str, Any]] | None = None,
                 options: WriterOptions | None = None,
                 clock: Callable[[], float] = time.monotonic,
                 publish_time_of: Callable[[str, dict], int | None] | None = None) -> None:
        self.path = Path(path)
        records = {name: _metadata_record(name, data) for name, data in (metadata or {}).items()}
        self._publish_time_of = publish_time_of
        self.options = options or WriterOptions()
        self._schemas = schemas or (lambda topic: None)
        self._metadata: dict[str, dict[str, str]] = {}
        self._clock = clock
        self._sequence: dict[str, int] = {}
        self._index = 0
        self._ratio = 1.0
        self.paths: list[Path] = []
        self.message_count = 0
        self._file: _File | None = None
        self._closed = False
        rotating = self.options.rotation is not None
        _refuse_name_clash(self.path, rotating)
        if not rotating and self.path.exists() and not self.options.overwrite:
            raise InvalidRecordingOptionError(
                f"{self.path} exists: a new recording would overwrite it; move it, choose "
                "another name or allow overwriting ('sensorimotor record --overwrite', "
                "'sensorimotor up --record-overwrite')")
        try:
            self._open_next()
            for name, record in records.items():
                self._add_record(name, record)
        except BaseException:
            self._discard()
            raise

    # -- writing ------------------------------------------------------------------
    def write(self, topic: str, payload: bytes, *, log_time: int,
              publish_time: int | None = None, encoding: str = "application/json") -> None:
        """Append one message.

        Parameters
        ----------
        topic : str
            Key expression the message was published on.
        payload : bytes
            The payload as received; a JSON object is stored as is, anything else is
            wrapped as ``sensorimotor.RawPayload`` (base64).
        log_time, publish_time : int
            Nanoseconds since the epoch; ``publish_time`` defaults to what
            ``publish_time_of`` finds in the message, else to ``log_time``.
        encoding : str
            The payload's Zenoh encoding, kept for wrapped payloads.

        Raises
        ------
        InvalidMessageError
            A time stamp is not an integer in [0, 2**64), the topic is not UTF-8 text or the
            payload is not bytes. Nothing was written (the writer stays usable).
        """
        file = self._writable()
        log_time, publish_time = self._checked(topic, payload, log_time, publish_time)
        payload, schema, publish_time = self._prepared(topic, payload, encoding, publish_time)
        if self._should_rotate(file, log_time, len(payload)):
            file = self._rotate()
        seq = self._sequence.get(topic, 0)
        before = file.stream.tell()
        file.writer.add_message(file.channel(topic, schema), log_time=log_time, data=payload,
                                publish_time=log_time if publish_time is None else publish_time,
                                sequence=seq)
        self._sequence[topic] = seq + 1  # only once it is written: a failed write leaves no gap
        if file.stream.tell() != before:  # the writer closed a full chunk by itself
            file.chunk_written(self._pending)
            self._pending = 0
        if file.first_log_time is None:
            file.first_log_time = log_time
        file.messages += 1
        self.message_count += 1
        self._pending += len(payload) + 64
        self.poll()

    def _checked(self, topic: str, payload: bytes, log_time: int,
                 publish_time: int | None) -> tuple[int, int | None]:
        """The time stamps as ints, once the arguments are known to make a valid record
        (mcap fails half-way through packing a bad one, and leaves the writer broken)."""
        log_time = _stamp("log_time", log_time)
        if publish_time is not None:
            publish_time = _stamp("publish_time", publish_time)
        if not isinstance(topic, str) or topic not in self._sequence:  # known ones are good
            _check_topic(topic)
        if not isinstance(payload, (bytes, bytearray)):
            raise InvalidMessageError(
                f"payload of {type(payload).__name__} on {topic!r}: must be bytes (encode "
                "text first, or use write_json for a mapping)")
        return log_time, publish_time

    def _prepared(self, topic: str, payload: bytes, encoding: str,
                  publish_time: int | None) -> tuple[bytes, MessageSchema, int | None]:
        """The payload to store (raw payloads wrapped), its schema and its publish time (the
        one given, else the one the message states, else None for the log time)."""
        schema = self._schemas(topic) or ANY_OBJECT
        document = _json_object(payload)
        if document is not None and publish_time is None and self._publish_time_of:
            publish_time = _stated_stamp(self._publish_time_of(topic, document))
        if document is None:
            payload = json.dumps({"encoding": encoding,
                                  "data": base64.b64encode(payload).decode()}).encode()
            schema = RAW_PAYLOAD
        return payload, schema, publish_time

    def write_json(self, topic: str, message: Mapping[str, Any], *, log_time: int,
                   publish_time: int | None = None) -> None:
        """Append a message given as a JSON-serialisable mapping."""
        self.write(topic, json.dumps(message, separators=(",", ":")).encode(),
                   log_time=log_time, publish_time=publish_time)

    def add_metadata(self, name: str, data: Mapping[str, Any]) -> None:
        """Write a metadata record now and repeat it at the start of every later part.

        Values that are not strings are stored as JSON.

        Raises
        ------
        InvalidMetadataError
            A value is not JSON-serialisable, or the name or a key or value is not UTF-8
            text. Nothing was written.
        """
        record = _metadata_record(name, data)
        self._writable()
        self._add_record(name, record)

    # -- durability -----------------------------------------------------------------
    def poll(self) -> bool:
        """Flush if the open chunk is older than ``flush_interval``; True if it flushed."""
        if self._pending and self._clock() - self._last_flush >= self.options.flush_interval:
            self.flush()
            return True
        return False

    def flush(self) -> None:
        """Close the open chunk and hand everything written so far to the OS."""
        file = self._writable()
        file.writer.flush()
        if self.options.fsync:
            os.fsync(file.stream.fileno())
        if self._pending:
            file.chunk_written(self._pending)
        self._pending = 0
        self._last_flush = self._clock()

    def close(self) -> None:
        """Finish the file (summary, footer); the writer cannot be used afterwards."""
        if not self._closed:
            self._closed = True
            if self._file is not None:
                self._file.finish()
                self._file = None

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    # -- internals ----------------------------------------------------------------
    def _writable(self) -> _File:
        if self._closed or self._file is None:
            raise WriterClosedError(self.path)
        return self._file

    def _add_record(self, name: str, record: dict[str, str]) -> None:
        self._metadata[name] = record
        file = self._writable()
        file.writer.add_metadata(name, record)
        file.stream.flush()

    def _discard(self) -> None:
        """Give up a writer whose construction failed: close and remove the file it made."""
        self._closed = True
        if self._file is not None:
            self._file.discard()
            self._file = None

    def _open_next(self) -> _File:
        rotation = self.options.rotation
        path = rotated_path(self.path, self._index) if rotation else self.path
        self._index += 1
        self._file = _File(path, self.options)
        self.paths.append(path)
        self._pending = 0
        self._last_flush = self._clock()
        for name, record in self._metadata.items():
            self._file.writer.add_metadata(name, record)
        self._file.stream.flush()  # a valid (empty) MCAP file from the first moment
        return self._file

    def _should_rotate(self, file: _File, log_time: int, size: int) -> bool:
        rotation = self.options.rotation
        if rotation is None or file.messages == 0:
            return False
        if rotation.max_bytes is not None:
            # the open chunk's bytes at the compression seen so far (counted uncompressed,
            # parts came out at a tenth of the size asked), with a tenth of headroom
            pending = (self._pending + size) * file.ratio(self._ratio) * 1.1
            if file.stream.tell() + pending + file.summary_bytes > rotation.max_bytes:
                return True
        if rotation.max_duration is not None and file.first_log_time is not None:
            return log_time - file.first_log_time >= rotation.max_duration * 1e9
        return False

    def _rotate(self) -> _File:
        assert self._file is not None
        self._ratio = self._file.ratio(self._ratio)  # the next part's first guess
        self._file.finish()
        return self._open_next()


def _stamp(name: str, value: object) -> int:
    """``value`` as an MCAP time stamp (numpy integers included, bools not).

    Raises
    ------
    InvalidMessageError
        It is not an integer in [0, 2**64): mcap would fail half-way through packing the
        record and leave the writer broken (a float from ``time.time() * 1e9`` is one).
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise InvalidMessageError(
            f"{name}={value!r} ({type(value).__name__}): a time stamp must be an integer "
            "number of nanoseconds since the epoch, e.g. time.time_ns()")
    stamp = int(value)
    if not 0 <= stamp < STAMP_LIMIT:
        raise InvalidMessageError(
            f"{name}={stamp}: a time stamp must be in [0, 2**64) nanoseconds since the epoch")
    return stamp


def _stated_stamp(value: object) -> int | None:
    """What ``publish_time_of`` found, if it is a valid time stamp; else None.

    A stated time is what the message itself says (e.g. an exchange's ``reply_time``, from
    another process), not an argument the caller could correct: refusing the write would
    drop a message the recorder was asked to keep. So an invalid one falls back to the log
    time, as for a message that states none, and the record stays valid.
    """
    try:
        return None if value is None else _stamp("publish_time", value)
    except InvalidMessageError:
        return None


def _check_topic(topic: object) -> None:
    """Raise :class:`InvalidMessageError` unless ``topic`` is text MCAP can store (UTF-8)."""
    if not isinstance(topic, str):
        raise InvalidMessageError(
            f"topic {topic!r} ({type(topic).__name__}): must be a str (a key expression)")
    if not _is_utf8(topic):
        raise InvalidMessageError(
            f"topic {topic!r} cannot be encoded as UTF-8 (it holds a lone surrogate, e.g. "
            "from bytes decoded with errors='surrogateescape'); decode it properly first")


def _is_utf8(text: str) -> bool:
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        return False
    return True


def _metadata_record(name: object, data: object) -> dict[str, str]:
    """A metadata record as MCAP stores it: string keys, strings kept, other values as JSON.

    Raises
    ------
    InvalidMetadataError
        ``data`` is no mapping, a value is not JSON-serialisable, or the name, a key or a
        value is not UTF-8 text.
    """
    if not isinstance(name, str) or not _is_utf8(name):
        raise InvalidMetadataError(f"metadata record name {name!r}: must be UTF-8 text")
    if not isinstance(data, Mapping):
        raise InvalidMetadataError(
            f"metadata record {name!r}: must be a mapping of keys to values, got "
            f"{type(data).__name__}")
    record = {str(key): _metadata_value(name, str(key), value) for key, value in data.items()}
    for key in record:
        if not _is_utf8(key):
            raise InvalidMetadataError(f"metadata record {name!r}: key {key!r} is not UTF-8 text")
    return record


def _metadata_value(name: str, key: str, value: object) -> str:
    if isinstance(value, str):
        if not _is_utf8(value):
            raise InvalidMetadataError(
                f"metadata record {name!r}, key {key!r}: the value is not UTF-8 text")
        return value
    try:
        return json.dumps(value, sort_keys=True)
    except (TypeError, ValueError, RecursionError) as exc:
        raise InvalidMetadataError(
            f"metadata record {name!r}, key {key!r}: the value is not JSON-serialisable "
            f"({exc}); pass strings, numbers, lists and dicts") from None


def _json_object(payload: bytes) -> dict | None:
    """``payload`` parsed, if it is strict UTF-8 JSON whose top level is an object; else None.

    NaN, Infinity and numbers beyond float range are not JSON (a reader would refuse the
    record), and a payload nested too deeply to parse is no object either: such payloads
    are kept as raw payloads. (A deeply nested one used to raise RecursionError here,
    which ended the recorder's writer thread.)
    """
    if not payload.lstrip()[:1] == b"{":
        return None
    try:
        # strict_json's fast path: the float callback of the standard library's parser
        # was half of the recorder's CPU per message (profiled under gateway load)
        document = strict_json.loads(payload)
    except strict_json.StrictJSONError:
        return None
    return document if isinstance(document, dict) else None
