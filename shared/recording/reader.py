"""Read MCAP recordings, including files that lost their footer.

A recorder killed with SIGKILL leaves a file with no summary and no footer, so the
``mcap`` library's seeking reader fails on it. :class:`McapScan` reads a file
front to back instead and stops cleanly at the first record that is incomplete: every
complete chunk before that is recovered. A chunk that fails its CRC or does not
decompress (a damaged disk or copy) is skipped and counted (``corrupt_chunks``), and
reading goes on with the next record; so is a record outside chunks that does not decode
(``corrupt_records``: a damaged header, metadata, schema or channel record). A record
whose length runs past the end of the file ends the reading there, as a cut would.
:func:`sensorimotor.recording.recovery.recover` writes the readable records into a new,
properly finished file.

A flipped bit in a record's opcode is silent to a reader that goes by opcodes: the MCAP
spec skips unknown opcodes, so a chunk would vanish with its messages. A complete file
states what it holds in its summary section, so a scan of one reads that first (it lies
before the footer, checked by the footer's CRC) and holds the data section to it: a record
at an offset the chunk indexes give is read as the chunk it is, whatever its opcode
(``hidden_chunks``); chunks or messages the summary states and the scan did not find are
counted (``unaccounted_chunks``, ``unaccounted_messages``); a summary that fails its CRC or
message indexes it lists that are missing say the file's indexes are damaged
(``index_damage``). Every one of these makes the file damaged. A file without a summary
(cut, or recovered from one) is read by its opcodes alone, and a footer not followed by the
closing magic is a damaged record, not the end.

Rotated recordings (``<stem>_0000.mcap``, ``<stem>_0001.mcap``, ...) read as one
stream through :func:`resolve_parts` / :func:`open_recording`.
"""

from __future__ import annotations

import dataclasses
import io
import json
import os
import struct
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    Header,
    Message,
    Metadata,
    Schema,
    Statistics,
)
from mcap.stream_reader import MAGIC_SIZE, CRCValidationError, breakup_chunk
from zstandard import ZstdDecompressor, ZstdError

from sensorimotor.recording.errors import (
    AmbiguousRecordingError,
    CorruptMessageError,
    NotARecordingError,
    RecordingNotFoundError,
    TruncatedRecordingError,
)
from sensorimotor.recording.writer import rotated_parts

MAGIC = bytes([137, 77, 67, 65, 80, 48, 13, 10])
RECOVERED = "recovered"
"""Metadata record :func:`~sensorimotor.recording.recovery.recover` adds: the source file,
its corrupt chunks skipped and the bytes lost after its last complete record (what the
recovered file does not hold)."""
_CORRUPT_RECORD = (McapError, struct.error, UnicodeDecodeError, OverflowError)
"""What mcap's record readers raise on damaged bytes: a field running past the record's
end (EndOfFile, or a short struct), a string that is not UTF-8, a length of 2**63 or more
(OverflowError from the read)."""
_CORRUPT_CHUNK = (*_CORRUPT_RECORD, CRCValidationError, ZstdError,
                  RuntimeError)  # lz4 reports a bad frame as RuntimeError
_RECORD_HEADER = struct.Struct("<BQ")
_RECORD_READERS = {Opcode.HEADER: Header.read, Opcode.SCHEMA: Schema.read,
                   Opcode.CHANNEL: Channel.read, Opcode.METADATA: Metadata.read}
"""Readers of the records outside chunks the scan uses (messages take their length too;
the footer ends the scan)."""
_FOOTER = struct.Struct("<BQQQI")
"""A footer record: opcode, length, summary start, summary offset start, summary CRC."""
_SUMMARY_BLOCK = 1 << 20
"""Bytes read at a time for the summary's CRC."""
_CHUNK_INDEX_HEAD = struct.Struct("<16xQ8xI")
"""What the scan takes from a chunk index record (decoding it whole took ~10 us each): its
chunk's offset and the byte length of its message index offsets (10 bytes each), which the
message index length, the compression's length and two sizes follow."""
_CHUNK_INDEX_REST = 8 + 4 + 8 + 8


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
class _Found:
    """What a scan counts to hold to the summary."""

    indexed_chunks: int = 0
    """Records read at an offset a chunk index gives."""
    message_indexes: int = 0
    messages: int = 0
    """Messages read (orphaned ones too)."""


@dataclass(frozen=True)
class _Summary:
    """What a complete file's summary section states about its data section; empty for a
    file without one (or whose summary this reader cannot decode)."""

    chunk_offsets: frozenset[int] = frozenset()
    message_indexes: int = 0
    """Message index records the chunk indexes list."""
    statistics: Statistics | None = None
    damage: str = ""
    """Why the summary cannot be trusted ("" if it can): it is not used then."""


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
        True when the footer was read (a footer that the closing magic does not follow is
        a damaged record, counted in ``corrupt_records``).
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
    hidden_chunks : int
        Chunks whose opcode is damaged, read at the offset the summary's chunk index gives
        (in ``chunks``): nothing of theirs is lost here, but a reader that goes by opcodes
        skips them.
    unaccounted_chunks : int
        Chunks the summary lists (by chunk index, or in its statistics' count) that were
        neither read nor found corrupt: lost with their messages.
    unaccounted_messages : int
        How many messages more or fewer than the summary's statistics count were found, when
        no lost chunk explains it (a message record lost, or another record read as one).
    index_damage : str
        Why the file's own indexes are damaged ("" if sound or absent): its summary fails
        its CRC, or message indexes its chunk indexes list are missing. What was read does
        not depend on them; readers that seek by them (Foxglove, the mcap CLI) do.

    The last four are known only for a complete file with a summary (and the last three
    once the footer was read). Each pass (``for message in scan``) reads the file again from
    the start and fills the fields afresh.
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
    hidden_chunks: int = 0
    unaccounted_chunks: int = 0
    unaccounted_messages: int = 0
    index_damage: str = ""
    _summary: _Summary = field(default_factory=_Summary, init=False, repr=False,
                               compare=False)
    _found: _Found = field(default_factory=_Found, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        self.path = Path(self.path)  # a str as well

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
            self._summary = _read_summary(stream)
            stream.seek(MAGIC_SIZE)
            self.end_offset = MAGIC_SIZE
            for offset, opcode, body in self._records(stream):
                if opcode == Opcode.FOOTER and _closes(stream):
                    self.complete = True
                    self._check_summary()
                    break
                yield from self._handle(offset, opcode, body)

    def _reset(self) -> None:
        """Forget what an earlier pass found."""
        self.header = None
        self.schemas, self.channels, self.metadata = {}, {}, {}
        self.chunks = self.corrupt_chunks = self.corrupt_records = self.orphaned = 0
        self.hidden_chunks = self.unaccounted_chunks = self.unaccounted_messages = 0
        self.end_offset = 0
        self.complete = False
        self.problem = self.damage = self.index_damage = ""
        self._summary, self._found = _Summary(), _Found()

    def _records(self, stream: io.BufferedReader) -> Iterator[tuple[int, int, bytes]]:
        """(offset, opcode, body) of each whole record from the stream's position on."""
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
            yield self.end_offset, opcode, body
            self.end_offset += _RECORD_HEADER.size + length

    def _handle(self, offset: int, opcode: int, body: bytes) -> Iterator[RecordedMessage]:
        if offset in self._summary.chunk_offsets:  # a chunk, whatever its opcode says
            self._found.indexed_chunks += 1
            yield from self._chunk(body, opcode, offset)
            return
        if opcode == Opcode.CHUNK:
            yield from self._chunk(body, opcode, offset)
            return
        if opcode == Opcode.MESSAGE_INDEX:
            self._found.message_indexes += 1
            return
        if opcode == Opcode.FOOTER:  # not the file's own, which the closing magic follows
            self._lose_record("a footer record before the end of the file (a damaged opcode?)")
            return
        try:
            record = self._decode(opcode, body)
        except _CORRUPT_RECORD as exc:  # skip it: its length was whole, so the next is found
            self._lose_record(f"{type(exc).__name__} in a {_opcode_name(opcode)} record: {exc}")
            return
        if isinstance(record, Header):
            self.header = record
        elif isinstance(record, Metadata):
            self.metadata[record.name] = dict(record.metadata)
        elif isinstance(record, Message):
            yield from self._message(record)
        elif record is not None:
            self._define(record)

    def _lose_record(self, damage: str) -> None:
        """Count a record outside chunks skipped as damaged; ``damage`` says why."""
        self.corrupt_records += 1
        self.damage = damage

    @staticmethod
    def _decode(opcode: int, body: bytes) -> Any:
        """The record of ``opcode`` outside chunks, if the scan uses that kind; else None."""
        stream = ReadDataStream(io.BytesIO(body))
        if opcode == Opcode.MESSAGE:
            return Message.read(stream, len(body))
        read = _RECORD_READERS.get(opcode)
        return read(stream) if read else None

    def _chunk(self, body: bytes, opcode: int, offset: int) -> Iterator[RecordedMessage]:
        hidden = "" if opcode == Opcode.CHUNK else (
            f"the chunk at byte {offset} has the opcode {opcode:#04x}")
        try:
            chunk = _decompressed(Chunk.read(ReadDataStream(io.BytesIO(body))))
            records = breakup_chunk(chunk, validate_crc=True)
        except _CORRUPT_CHUNK as exc:  # skip it: the records after it are intact
            self.corrupt_chunks += 1
            self.damage = f"{type(exc).__name__}: {exc}" + (f"; {hidden}" if hidden else "")
            return
        self.chunks += 1
        if hidden:
            self.hidden_chunks += 1
            self.damage = hidden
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
        self._found.messages += 1
        channel = self.channels.get(record.channel_id)
        if channel is None:  # its channel record was in a corrupt chunk: lost with it
            self.orphaned += 1
            return
        schema = self.schemas.get(channel.schema_id)
        yield RecordedMessage(channel.topic, schema.name if schema else "", record.log_time,
                              record.publish_time, record.sequence, record.data,
                              record.channel_id)

    def _check_summary(self) -> None:
        """Hold what the scan found to what the summary states (at the footer)."""
        summary, found = self._summary, self._found
        self.index_damage = summary.damage
        stated = summary.statistics
        self.unaccounted_chunks = max(
            len(summary.chunk_offsets) - found.indexed_chunks,
            (stated.chunk_count if stated else 0) - self.chunks - self.corrupt_chunks, 0)
        if stated and not (self.corrupt_chunks or self.unaccounted_chunks or self.orphaned):
            self.unaccounted_messages = abs(stated.message_count - found.messages)
        if self.unaccounted_chunks or self.unaccounted_messages:
            listed = (f"{stated.chunk_count} chunk(s) and {stated.message_count} message(s)"
                      if stated else f"{len(summary.chunk_offsets)} chunk(s)")
            self.damage = (f"the summary states {listed}; {self.chunks + self.corrupt_chunks}"
                           f" chunk(s) and {found.messages} message(s) were found")
        missing = summary.message_indexes - found.message_indexes
        if missing > 0 and not self.index_damage:
            self.index_damage = (f"{missing} of the {summary.message_indexes} message indexes "
                                 "the summary's chunk indexes list are missing")


def _read_summary(stream: io.BufferedReader) -> _Summary:
    """The summary of the file ``stream`` reads, found by the footer before the closing
    magic."""
    footer_at = os.fstat(stream.fileno()).st_size - _FOOTER.size - MAGIC_SIZE
    if footer_at < MAGIC_SIZE:
        return _Summary()
    stream.seek(footer_at)
    tail = stream.read(_FOOTER.size + MAGIC_SIZE)
    opcode, length, start, _, crc = _FOOTER.unpack_from(tail)
    if (tail[_FOOTER.size:] != MAGIC or opcode != Opcode.FOOTER
            or length != _FOOTER.size - _RECORD_HEADER.size or not start):
        return _Summary()  # cut, a footer of another kind, or written without a summary
    if not MAGIC_SIZE <= start <= footer_at:
        return _Summary(damage=f"the footer puts the summary at byte {start}, outside the "
                               f"{footer_at} bytes before it")
    if crc and _summary_crc(stream, start, footer_at, tail[:_FOOTER.size - 4]) != crc:
        return _Summary(damage="the summary section fails its CRC")
    try:
        return _summary_of(_summary_records(stream, start, footer_at))
    except _CORRUPT_RECORD:  # records this reader does not know (its CRC, if any, holds)
        return _Summary()


def _summary_crc(stream: io.BufferedReader, start: int, end: int, footer_head: bytes) -> int:
    """CRC-32 of the bytes from ``start`` to ``end`` and then ``footer_head``: what the
    footer's summary CRC covers."""
    stream.seek(start)
    crc = 0
    for _ in range(start, end, _SUMMARY_BLOCK):
        crc = zlib.crc32(stream.read(min(_SUMMARY_BLOCK, end - stream.tell())), crc)
    return zlib.crc32(footer_head, crc)


def _summary_records(stream: io.BufferedReader, start: int,
                     end: int) -> Iterator[tuple[int, bytes]]:
    """(opcode, body) of the chunk index and statistics records between ``start`` and
    ``end``.

    Raises
    ------
    McapError
        A record runs past ``end``.
    """
    stream.seek(start)
    position = start
    while position < end:
        head = stream.read(_RECORD_HEADER.size)
        opcode, length = _RECORD_HEADER.unpack(head)  # a short head: struct.error
        position += _RECORD_HEADER.size + length
        if position > end:
            raise McapError(f"a {_opcode_name(opcode)} record runs past the footer")
        if opcode in (Opcode.CHUNK_INDEX, Opcode.STATISTICS):
            yield opcode, stream.read(length)
        else:
            stream.seek(position)


def _summary_of(records: Iterable[tuple[int, bytes]]) -> _Summary:
    """What the chunk index and statistics ``records`` state."""
    offsets: set[int] = set()
    message_indexes = 0
    statistics = None
    for opcode, body in records:
        if opcode == Opcode.STATISTICS:
            statistics = Statistics.read(ReadDataStream(io.BytesIO(body)))
            continue
        offset, indexes = _chunk_index(body)
        offsets.add(offset)
        message_indexes += indexes
    return _Summary(frozenset(offsets), message_indexes, statistics)


def _chunk_index(body: bytes) -> tuple[int, int]:
    """The chunk's offset and the number of message indexes a chunk index record states.

    Raises
    ------
    McapError or struct.error
        The record is shorter than what it states.
    """
    offset, index_bytes = _CHUNK_INDEX_HEAD.unpack_from(body)
    if index_bytes % 10 or len(body) < _CHUNK_INDEX_HEAD.size + index_bytes + _CHUNK_INDEX_REST:
        raise McapError("a chunk index's message index offsets run past its end")
    return offset, index_bytes // 10


def _closes(stream: io.BufferedReader) -> bool:
    """Whether a footer record just read is the file's own: the closing magic follows it,
    or at most as many bytes as the magic has (the magic cut or damaged). Elsewhere it is a
    damaged record (a chunk's opcode with a bit flipped reads as one)."""
    after = stream.read(MAGIC_SIZE + 1)
    stream.seek(-len(after), io.SEEK_CUR)
    return after.startswith(MAGIC) or len(after) <= MAGIC_SIZE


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
    """Damaged parts (corrupt chunks or records, or what the summary states and was not
    found, as :func:`damaged` tells): what was skipped and why."""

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
    """What each damaged part lost (or hid from other readers), in words."""
    return {s.path: _damage(s) for s in scans
            if s.corrupt_chunks or s.orphaned or s.corrupt_records or s.hidden_chunks
            or s.unaccounted_chunks or s.unaccounted_messages or s.index_damage}


_SCAN_LOSSES = (
    ("unaccounted_chunks", "chunk(s) the summary lists not found, their messages lost"),
    ("unaccounted_messages", "message(s) more or fewer found than the summary counts (a "
                             "record lost, or read as a message)"),
    ("corrupt_records", "corrupt record(s) outside chunks skipped (header, metadata, schema, "
                        "channel or message), what they held lost"),
    ("hidden_chunks", "chunk(s) with a damaged opcode, read by the summary's chunk index "
                      "(readers that go by opcodes skip them)"),
)
"""The counted damage of a scan beside the corrupt chunks, in the words :func:`damaged`
uses."""


def _damage(scan: McapScan) -> str:
    losses = []
    if scan.corrupt_chunks or scan.orphaned:
        losses.append(f"{scan.corrupt_chunks} corrupt chunk(s) skipped, their messages lost"
                      + (f", and {scan.orphaned} later messages of the channels defined there"
                         if scan.orphaned else ""))
    for count, text in _SCAN_LOSSES:
        if getattr(scan, count):
            losses.append(f"{getattr(scan, count)} {text}")
    if scan.index_damage:
        losses.append(f"the file's indexes are damaged: {scan.index_damage} (readers that "
                      "seek by them may miss messages or refuse the file)")
    return "; ".join(losses) + (f" ({scan.damage})" if scan.damage else "")


def _opcode_name(opcode: int) -> str:
    try:
        return Opcode(opcode).name.lower()
    except ValueError:
        return f"opcode-{opcode:#x}"
