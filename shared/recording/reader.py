"""Read MCAP recordings, including files that lost their footer.

A recorder killed with SIGKILL leaves a file with no summary and no footer, so the
``mcap`` library's seeking reader fails on it. :class:`McapScan` reads a file
front to back instead and stops cleanly at the first record that is incomplete: every
complete chunk before that is recovered. A chunk that fails its CRC or does not
decompress (a damaged disk or copy) is skipped and counted (``corrupt_chunks``), and
reading goes on with the next record; so is a record outside chunks that does not decode
(``corrupt_records``: a damaged header, metadata, schema or channel record). A record
whose length runs past the end of the file ends the reading there, as a cut would.
:func:`recover` writes the readable records into a new, properly finished file.

Rotated recordings (``<stem>_0000.mcap``, ``<stem>_0001.mcap``, ...) read as one
stream through :func:`resolve_parts` / :func:`open_recording`.
"""

from __future__ import annotations

import dataclasses
import io
import json
import os
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import MAGIC_SIZE, CRCValidationError, breakup_chunk
from mcap.writer import CompressionType, Writer
from zstandard import ZstdDecompressor, ZstdError

from sensorimotor.recording.errors import (
    AmbiguousRecordingError,
    CorruptMessageError,
    InvalidRecordingOptionError,
    NotARecordingError,
    RecordingNotFoundError,
    TruncatedRecordingError,
)
from sensorimotor.recording.writer import rotated_parts

MAGIC = bytes([137, 77, 67, 65, 80, 48, 13, 10])
RECOVERED = "recovered"
"""Metadata record :func:`recover` adds: the source file, its corrupt chunks skipped and
the bytes lost after its last complete record (what the recovered file does not hold)."""
_CORRUPT_RECORD = (McapError, struct.error, UnicodeDecodeError, OverflowError)
"""What mcap's record readers raise on damaged bytes: a field running past the record's
end (EndOfFile, or a short struct), a string that is not UTF-8, a length of 2**63 or more
(OverflowError from the read)."""
_CORRUPT_CHUNK = (*_CORRUPT_RECORD, CRCValidationError, ZstdError,
                  RuntimeError)  # lz4 reports a bad frame as RuntimeError
_RECORD_HEADER = struct.Struct("<BQ")
_RECORD_READERS = {Opcode.HEADER: Header.read, Opcode.SCHEMA: Schema.read,
                   Opcode.CHANNEL: Channel.read, Opcode.METADATA: Metadata.read,
                   Opcode.FOOTER: Footer.read}
"""Readers of the records outside chunks the scan uses (messages take their length too)."""


@dataclass(frozen=True)
class RecordedMessage:
    """One message of a recording, with its channel resolved.

    Attributes
    ----------
    topic : str
        Key expression of its channel.
    schema_name : str
    log_time, publish_time : int
        Nanoseconds since the epoch.
    sequence : int
        Per-topic counter written by the recorder.
    data : bytes
        The JSON payload.
    channel_id : int
        Id of its channel in its own file (ids differ between parts of a rotation).
    """

    topic: str
    schema_name: str
    log_time: int
    publish_time: int
    sequence: int
    data: bytes
    channel_id: int = 0

    def decoded(self) -> Any:
        """The payload parsed as JSON.

        Raises
        ------
        CorruptMessageError
            The payload is not JSON (a damaged recording).
        """
        try:
            return json.loads(self.data)
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise CorruptMessageError(self.topic, self.sequence, str(exc)) from exc


@dataclass
class McapScan:
    """Sequential reader of one file; iterate it for messages, then read its fields.

    Attributes (filled while iterating)
    -----------------------------------
    header : Header or None
    schemas, channels : dict
        Records by id, as defined so far.
    metadata : dict
        Metadata record name -> {key: value}.
    chunks : int
        Complete chunks read.
    complete : bool
        True when the footer and closing magic were read.
    end_offset : int
        Byte offset after the last complete record.
    problem : str
        Why reading stopped early ("" for a complete file).
    corrupt_chunks : int
        Chunks skipped because they failed their CRC or did not decompress; ``damage``
        says why the last one (of these or of the corrupt records) did.
    corrupt_records : int
        Records outside chunks (header, metadata, schema, channel, message) skipped because
        they do not decode: what they held is lost.
    orphaned : int
        Messages skipped because their channel was defined in a corrupt chunk.

    Each pass (``for message in scan``) reads the file again from the start and fills the
    fields afresh.
    """

    path: Path
    header: Header | None = None
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    chunks: int = 0
    complete: bool = False
    end_offset: int = 0
    problem: str = ""
    corrupt_chunks: int = 0
    damage: str = ""
    orphaned: int = 0
    corrupt_records: int = 0

    def __iter__(self) -> Iterator[RecordedMessage]:
        self._reset()  # a second pass stopped at once: `complete` was still True
        if not self.path.is_file():
            raise RecordingNotFoundError(self.path)
        with open(self.path, "rb") as stream:
            magic = stream.read(MAGIC_SIZE)
            if magic != MAGIC:
                if MAGIC.startswith(magic):  # killed before the header reached the disk
                    self.problem = "file ends inside the magic bytes"
                    return
                raise NotARecordingError(self.path, "bad magic bytes")
            self.end_offset = MAGIC_SIZE
            for opcode, body in self._records(stream):
                yield from self._handle(opcode, body)
                if self.complete:
                    break

    def _reset(self) -> None:
        """Forget what an earlier pass found."""
        self.header = None
        self.schemas, self.channels, self.metadata = {}, {}, {}
        self.chunks = self.corrupt_chunks = self.corrupt_records = self.orphaned = 0
        self.end_offset = 0
        self.complete = False
        self.problem = self.damage = ""

    def _records(self, stream: io.BufferedReader) -> Iterator[tuple[int, bytes]]:
        size = os.fstat(stream.fileno()).st_size
        while True:
            head = stream.read(_RECORD_HEADER.size)
            if len(head) < _RECORD_HEADER.size:
                self.problem = "file ends without a footer" if not head else "cut inside a record"
                return
            opcode, length = _RECORD_HEADER.unpack(head)
            if length > size - stream.tell():  # the file may have grown (being written)
                size = os.fstat(stream.fileno()).st_size
            left = size - stream.tell()
            if length > left:  # not read: a damaged length would ask for exabytes
                self.problem = (f"cut inside a {_opcode_name(opcode)} record ({left} of "
                                f"its {length} bytes; or a damaged length)")
                return
            body = stream.read(length)
            if len(body) < length:  # shrank since
                self.problem = f"cut inside a {_opcode_name(opcode)} record"
                return
            yield opcode, body
            self.end_offset += _RECORD_HEADER.size + length

    def _handle(self, opcode: int, body: bytes) -> Iterator[RecordedMessage]:
        if opcode == Opcode.CHUNK:
            yield from self._chunk(body)
            return
        try:
            record = self._decode(opcode, body)
        except _CORRUPT_RECORD as exc:  # skip it: its length was whole, so the next is found
            self.corrupt_records += 1
            self.damage = f"{type(exc).__name__} in a {_opcode_name(opcode)} record: {exc}"
            return
        if isinstance(record, Header):
            self.header = record
        elif isinstance(record, Metadata):
            self.metadata[record.name] = dict(record.metadata)
        elif isinstance(record, Message):
            yield from self._message(record)
        elif isinstance(record, Footer):
            self.complete = True
        elif record is not None:
            self._define(record)

    @staticmethod
    def _decode(opcode: int, body: bytes) -> Any:
        """The record of ``opcode`` outside chunks, if the scan uses that kind; else None."""
        stream = ReadDataStream(io.BytesIO(body))
        if opcode == Opcode.MESSAGE:
            return Message.read(stream, len(body))
        read = _RECORD_READERS.get(opcode)
        return read(stream) if read else None

    def _chunk(self, body: bytes) -> Iterator[RecordedMessage]:
        try:
            chunk = _decompressed(Chunk.read(ReadDataStream(io.BytesIO(body))))
            records = breakup_chunk(chunk, validate_crc=True)
        except _CORRUPT_CHUNK as exc:  # skip it: the records after it are intact
            self.corrupt_chunks += 1
            self.damage = f"{type(exc).__name__}: {exc}"
            return
        self.chunks += 1
        for record in records:
            if isinstance(record, Message):
                yield from self._message(record)
            else:
                self._define(record)

    def _define(self, record: Any) -> None:
        if isinstance(record, Schema):
            self.schemas[record.id] = record
        elif isinstance(record, Channel):
            self.channels[record.id] = record

    def _message(self, record: Message) -> Iterator[RecordedMessage]:
        channel = self.channels.get(record.channel_id)
        if channel is None:  # its channel record was in a corrupt chunk: lost with it
            self.orphaned += 1
            return
        schema = self.schemas.get(channel.schema_id)
        yield RecordedMessage(channel.topic, schema.name if schema else "", record.log_time,
                              record.publish_time, record.sequence, record.data,
                              record.channel_id)


def _decompressed(chunk: Chunk) -> Chunk:
    """``chunk`` with its zstd data decompressed (other compressions as they are).

    mcap's reader asks zstd for an output of the size the chunk states, so a damaged size
    asked for exabytes (MemoryError, OverflowError); a streaming decompressor needs none.
    The CRC is checked after, on what came out.
    """
    if chunk.compression != "zstd":
        return chunk
    decompressor = ZstdDecompressor().decompressobj()
    data = decompressor.decompress(chunk.data)
    if not decompressor.eof:  # the one-shot decompressor refuses a cut frame too
        raise ZstdError("the chunk's zstd frame is incomplete")
    return dataclasses.replace(chunk, compression="", data=data)


def resolve_parts(path: str | Path) -> list[Path]:
    """The file itself, or the parts ``<stem>_NNNN<suffix>`` of a rotated recording."""
    path = Path(path)
    parts = rotated_parts(path)
    if path.is_file():
        if parts:
            raise AmbiguousRecordingError(path, parts)
        return [path]
    if not parts:
        raise RecordingNotFoundError(path)
    return parts


@dataclass
class Recording:
    """A whole recording in memory: messages of every part in order, and their metadata."""

    paths: list[Path]
    messages: list[RecordedMessage]
    metadata: dict[str, dict[str, str]]
    schemas: dict[str, Schema]
    complete: bool
    problems: dict[Path, str]
    damaged: dict[Path, str] = field(default_factory=dict)
    """Parts with corrupt chunks (their messages are lost): what was skipped and why."""

    def topics(self) -> list[str]:
        return sorted({m.topic for m in self.messages})


def iter_messages(path: str | Path, *, require_complete: bool = False,
                  scans: list[McapScan] | None = None) -> Iterator[RecordedMessage]:
    """Messages of a recording (all parts) in file order.

    Parameters
    ----------
    require_complete : bool
        Raise :class:`TruncatedRecordingError` at a part without footer instead of
        yielding only its complete chunks.
    scans : list, optional
        Receives the :class:`McapScan` of each part (for metadata and completeness).
    """
    for part in resolve_parts(path):
        scan = McapScan(part)
        if scans is not None:
            scans.append(scan)
        yield from scan
        if require_complete and not scan.complete:
            raise TruncatedRecordingError(part, scan.end_offset)


def open_recording(path: str | Path, *, require_complete: bool = False) -> Recording:
    """Read a whole recording (every part) into memory."""
    scans: list[McapScan] = []
    messages = list(iter_messages(path, require_complete=require_complete, scans=scans))
    metadata: dict[str, dict[str, str]] = {}
    schemas: dict[str, Schema] = {}
    for scan in scans:
        metadata.update(scan.metadata)
        schemas.update({s.name: s for s in scan.schemas.values()})
    return Recording([s.path for s in scans], messages, metadata, schemas,
                     all(s.complete for s in scans),
                     {s.path: s.problem for s in scans if not s.complete}, damaged(scans))


def damaged(scans: list[McapScan]) -> dict[Path, str]:
    """What each part with corrupt chunks or records lost, in words."""
    return {s.path: _damage(s) for s in scans
            if s.corrupt_chunks or s.orphaned or s.corrupt_records}


def _damage(scan: McapScan) -> str:
    losses = []
    if scan.corrupt_chunks or scan.orphaned:
        losses.append(f"{scan.corrupt_chunks} corrupt chunk(s) skipped, their messages lost"
                      + (f", and {scan.orphaned} later messages of the channels defined there"
                         if scan.orphaned else ""))
    if scan.corrupt_records:
        losses.append(f"{scan.corrupt_records} corrupt record(s) outside chunks skipped "
                      "(header, metadata, schema, channel or message), what they held lost")
    return "; ".join(losses) + f" ({scan.damage})"


@dataclass(frozen=True)
class RecoveryReport:
    """What :func:`recover` salvaged."""

    source: Path
    output: Path
    messages: int
    chunks: int
    was_complete: bool
    lost_bytes: int
    problem: str
    corrupt_chunks: int = 0
    corrupt_records: int = 0

    def as_dict(self) -> dict[str, Any]:
        return {"source": str(self.source), "output": str(self.output),
                "messages": self.messages, "chunks": self.chunks,
                "was_complete": self.was_complete, "lost_bytes": self.lost_bytes,
                "problem": self.problem, "corrupt_chunks": self.corrupt_chunks,
                "corrupt_records": self.corrupt_records}


def lost_in_recovery(metadata: dict[str, dict[str, str]]) -> str | None:
    """What a recovered recording (its ``recovered`` metadata) lost, in words; None if
    it was not recovered or lost nothing."""
    info = metadata.get(RECOVERED)
    if not info:
        return None
    corrupt, lost = int(info.get("corrupt_chunks", 0) or 0), int(info.get("lost_bytes", 0) or 0)
    records = int(info.get("corrupt_records", 0) or 0)
    if not corrupt and not lost and not records:
        return None
    parts = ([f"{corrupt} corrupt chunk(s) skipped"] if corrupt else []) + (
        [f"{records} corrupt record(s) outside chunks skipped"] if records else []) + (
        [f"{lost} bytes after the last complete record dropped"] if lost else [])
    return f"recovered from {info.get('from', '?')}: {' and '.join(parts)}"


def recover(source: str | Path, output: str | Path | None = None, *,
            overwrite: bool = False) -> RecoveryReport:
    """Copy every complete chunk of ``source`` into a finished MCAP file.

    Parameters
    ----------
    source : path
        A file, usually one without footer.
    output : path, optional
        Defaults to ``<stem>.recovered<suffix>`` beside the source.
    overwrite : bool
        Replace an existing ``output``. By default it is refused: recovering into a complete
        recording (or an earlier recovery) would replace it with what was salvaged. The
        source itself is refused either way.

    Raises
    ------
    InvalidRecordingOptionError
        ``output`` is the source, or exists and ``overwrite`` is False.
    """
    source = Path(source)
    output = Path(output) if output else source.with_name(
        f"{source.stem}.recovered{source.suffix or '.mcap'}")
    if output.exists() and source.exists() and output.resolve() == source.resolve():
        raise InvalidRecordingOptionError(
            f"the output {output} is the recording itself: recover writes a new file "
            "(give another -o, then replace the original if you want)")
    if output.exists() and not overwrite:
        raise InvalidRecordingOptionError(
            f"{output} exists: recover would replace it with what it salvages; move it, "
            "choose another output or allow replacing it ('sensorimotor recordings recover "
            "--overwrite', overwrite=True)")
    partial = output.with_name(f".{output.name}.partial")
    try:
        report = _copy_readable(source, partial, output)
    except OSError as exc:
        partial.unlink(missing_ok=True)
        if exc.filename != str(partial):
            raise
        raise type(exc)(exc.errno, exc.strerror, str(output)) from None  # the path given
    except BaseException:
        partial.unlink(missing_ok=True)
        raise
    partial.replace(output)  # whole or not at all
    return report


def _copy_readable(source: Path, path: Path, output: Path) -> RecoveryReport:
    """Write every readable record of ``source`` to ``path``; the report names ``output``."""
    scan = McapScan(source)
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    written: dict[str, dict[str, str]] = {}
    count = 0
    with open(path, "wb") as stream:
        writer = Writer(stream, compression=CompressionType.ZSTD)
        started = False
        for message in scan:
            if not started:
                writer.start(profile=scan.header.profile if scan.header else "",
                             library=scan.header.library if scan.header else "")
                _copy_metadata(writer, scan, written)
                started = True
            channel_ids.setdefault(message.channel_id, _copy_channel(
                writer, scan, message.channel_id, schema_ids))
            writer.add_message(channel_ids[message.channel_id], log_time=message.log_time,
                               data=message.data, publish_time=message.publish_time,
                               sequence=message.sequence)
            count += 1
        if not started:
            writer.start(library=scan.header.library if scan.header else "")
        # and what came after the first message, e.g. the models' content hashes, which the
        # recorder adds once the models are loaded (they were lost)
        _copy_metadata(writer, scan, written)
        lost = 0 if scan.complete else source.stat().st_size - scan.end_offset
        writer.add_metadata(RECOVERED, _recovered_record(source, scan, lost))
        writer.finish()
    return RecoveryReport(source, output, count, scan.chunks, scan.complete, lost,
                          scan.problem, scan.corrupt_chunks, scan.corrupt_records)


def _copy_metadata(writer: Writer, scan: McapScan, written: dict[str, dict[str, str]]) -> None:
    """Write each metadata record the scan holds that ``written`` does not (new, or with a
    newer value), so the recovered file reads as its source does: the last record of a
    name wins, as in :func:`open_recording`."""
    for name, data in scan.metadata.items():
        if written.get(name) != data:
            writer.add_metadata(name, data)
            written[name] = data


def _recovered_record(source: Path, scan: McapScan, lost: int) -> dict[str, str]:
    """The ``recovered`` metadata: what the recovered file does not hold."""
    record = {"from": source.name, "corrupt_chunks": str(scan.corrupt_chunks),
              "lost_bytes": str(lost), "problem": scan.problem or ""}
    if scan.corrupt_records:  # only then: the record of a clean recovery is as it was
        record["corrupt_records"] = str(scan.corrupt_records)
    return record


def _copy_channel(writer: Writer, scan: McapScan, channel_id: int,
                  schema_ids: dict[int, int]) -> int:
    channel = scan.channels[channel_id]
    if channel.schema_id and channel.schema_id not in schema_ids:
        schema = scan.schemas.get(channel.schema_id)
        # its schema record may have been in a corrupt chunk: the channel goes on without
        # one (its messages are JSON all the same)
        schema_ids[channel.schema_id] = 0 if schema is None else writer.register_schema(
            schema.name, schema.encoding, schema.data)
    return writer.register_channel(channel.topic, channel.message_encoding,
                                   schema_ids.get(channel.schema_id, 0), dict(channel.metadata))


def _opcode_name(opcode: int) -> str:
    try:
        return Opcode(opcode).name.lower()
    except ValueError:
        return f"opcode-{opcode:#x}"
