"""Recovery of damaged or unfinished MCAP recordings into new, finished files.

:func:`recover` copies every record that :class:`~sensorimotor.recording.reader.McapScan`
can read (complete chunks of a file cut by SIGKILL, everything but the corrupt chunks of a
damaged one) into a new file, never over the source, and notes in its ``recovered``
metadata what was lost; :func:`lost_in_recovery` reads that note back (replay warns with it).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mcap.writer import CompressionType, Writer

from sensorimotor.recording.errors import InvalidRecordingOptionError
from sensorimotor.recording.reader import RECOVERED, McapScan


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
    unaccounted_chunks: int = 0
    """Chunks the source's summary lists that were not found (lost)."""
    unaccounted_messages: int = 0
    hidden_chunks: int = 0
    """Chunks with a damaged opcode, found by the source's chunk index and copied."""

    def as_dict(self) -> dict[str, Any]:
        return {**dataclasses.asdict(self), "source": str(self.source),
                "output": str(self.output)}


def lost_in_recovery(metadata: dict[str, dict[str, str]]) -> str | None:
    """What a recovered recording (its ``recovered`` metadata) lost, in words; None if
    it was not recovered or lost nothing."""
    info = metadata.get(RECOVERED)
    if not info:
        return None
    counts = {key: int(info.get(key, 0) or 0) for key in _LOSSES}
    parts = [text.format(counts[key]) for key, text in _LOSSES.items() if counts[key]]
    if not parts:
        return None
    return f"recovered from {info.get('from', '?')}: {' and '.join(parts)}"


_LOSSES = {"corrupt_chunks": "{} corrupt chunk(s) skipped",
           "unaccounted_chunks": "{} chunk(s) its summary lists not found",
           "unaccounted_messages": "{} message(s) more or fewer than its summary counts",
           "corrupt_records": "{} corrupt record(s) outside chunks skipped",
           "lost_bytes": "{} bytes after the last complete record dropped"}
"""What the ``recovered`` metadata counts that the recovered file does not hold, in words."""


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
            if message.channel_id not in channel_ids:
                channel_ids[message.channel_id] = _copy_channel(writer, scan, message.channel_id,
                                                                schema_ids)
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
                          scan.problem, scan.corrupt_chunks, scan.corrupt_records,
                          scan.unaccounted_chunks, scan.unaccounted_messages,
                          scan.hidden_chunks)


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
    for key in ("corrupt_records", "unaccounted_chunks", "unaccounted_messages"):
        if getattr(scan, key):  # only then: the record of a clean recovery is as it was
            record[key] = str(getattr(scan, key))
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
