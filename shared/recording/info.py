"""Summaries of recordings, in the manner of ``mcap info``.

The summary is counted from the messages themselves (a full scan), not taken from
the file's summary section, so it is also right for a file that lost its footer.
"""

from __future__ import annotations

import datetime as dt
import json
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sensorimotor.recording.reader import McapScan, damaged, iter_messages


@dataclass(frozen=True)
class ChannelInfo:
    """One topic/schema pair of a recording."""

    topic: str
    schema_name: str
    schema_encoding: str
    message_encoding: str
    messages: int
    first_log_time: int
    last_log_time: int

    def rate_hz(self) -> float:
        span = (self.last_log_time - self.first_log_time) / 1e9
        return (self.messages - 1) / span if self.messages > 1 and span > 0 else 0.0


@dataclass(frozen=True)
class RecordingInfo:
    """What :func:`summarize` found; ``as_dict()`` is the JSON form."""

    paths: list[Path]
    library: str
    messages: int
    chunks: int
    start_time: int | None
    end_time: int | None
    channels: list[ChannelInfo]
    schemas: dict[str, str]
    metadata: dict[str, dict[str, str]]
    complete: bool
    problems: dict[str, str] = field(default_factory=dict)
    damaged: dict[str, str] = field(default_factory=dict)

    @property
    def duration(self) -> float:
        """Seconds between the first and last log time (0 when empty)."""
        if self.start_time is None or self.end_time is None:
            return 0.0
        return (self.end_time - self.start_time) / 1e9

    def as_dict(self) -> dict[str, Any]:
        return {
            "paths": [str(p) for p in self.paths], "library": self.library,
            "messages": self.messages, "chunks": self.chunks,
            "start_time": self.start_time, "end_time": self.end_time,
            "duration_s": self.duration, "complete": self.complete,
            "problems": self.problems, "damaged": self.damaged, "schemas": self.schemas,
            "metadata": self.metadata,
            "channels": [{"topic": c.topic, "schema": c.schema_name,
                          "schema_encoding": c.schema_encoding,
                          "message_encoding": c.message_encoding, "messages": c.messages,
                          "rate_hz": round(c.rate_hz(), 3)} for c in self.channels],
        }


def summarize(path: str | Path) -> RecordingInfo:
    """Count channels, schemas, messages and the time range of a recording (all parts)."""
    scans: list[McapScan] = []
    counts: Counter[tuple[str, str]] = Counter()
    first: dict[tuple[str, str], int] = {}
    last: dict[tuple[str, str], int] = {}
    for message in iter_messages(path, scans=scans):
        key = (message.topic, message.schema_name)
        counts[key] += 1
        first.setdefault(key, message.log_time)
        first[key] = min(first[key], message.log_time)
        last[key] = max(last.get(key, message.log_time), message.log_time)
    encodings: dict[tuple[str, str], tuple[str, str]] = {}
    schemas: dict[str, str] = {}
    metadata: dict[str, dict[str, str]] = {}
    for scan in scans:
        metadata.update(scan.metadata)
        for channel in scan.channels.values():
            schema = scan.schemas.get(channel.schema_id)
            name = schema.name if schema else ""
            schema_encoding = schema.encoding if schema else ""
            encodings[(channel.topic, name)] = (schema_encoding, channel.message_encoding)
            if schema:
                schemas[schema.name] = schema.encoding
    channels = [ChannelInfo(topic, name, *encodings.get((topic, name), ("", "")),
                            counts[(topic, name)], first[(topic, name)], last[(topic, name)])
                for topic, name in sorted(counts)]
    header = scans[0].header if scans else None
    return RecordingInfo(
        paths=[s.path for s in scans], library=header.library if header else "",
        messages=sum(counts.values()), chunks=sum(s.chunks for s in scans),
        start_time=min(first.values()) if first else None,
        end_time=max(last.values()) if last else None,
        channels=channels, schemas=schemas, metadata=metadata,
        complete=all(s.complete for s in scans),
        problems={str(s.path): s.problem for s in scans if not s.complete},
        damaged={str(path): text for path, text in damaged(scans).items()})


def format_info(info: RecordingInfo) -> str:
    """Human-readable summary, laid out like ``mcap info``."""
    lines = [f"files:     {', '.join(str(p) for p in info.paths)}",
             f"library:   {info.library}",
             f"messages:  {info.messages}",
             f"chunks:    {info.chunks}",
             f"duration:  {info.duration:.3f}s",
             f"start:     {_stamp(info.start_time)}",
             f"end:       {_stamp(info.end_time)}",
             f"complete:  {'yes' if info.complete else 'NO (no footer; recover it)'}"]
    for path, problem in info.problems.items():
        lines.append(f"  {path}: {problem}")
    if info.damaged:
        lines.append("damaged:   YES (what each part lost or hides below; "
                     "'sensorimotor recordings recover' writes a sound copy)")
    for path, text in info.damaged.items():
        lines.append(f"  {path}: {text}")
    lines.append("channels:")
    width = max((len(c.topic) for c in info.channels), default=0)
    for c in info.channels:
        lines.append(f"\t{c.topic:<{width}}  {c.messages:>7} msgs ({c.rate_hz():8.2f} Hz) : "
                     f"{c.schema_name} [{c.schema_encoding}] / {c.message_encoding}")
    lines.append(f"schemas:   {len(info.schemas)}")
    lines.append(f"metadata:  {len(info.metadata)}")
    for name, record in info.metadata.items():
        text = json.dumps(record, sort_keys=True)
        lines.append(f"\t{name}: {text if len(text) <= 160 else text[:157] + '...'}")
    return "\n".join(lines)


def _stamp(ns: int | None) -> str:
    if ns is None:
        return "-"
    when = dt.datetime.fromtimestamp(ns / 1e9, tz=dt.UTC).isoformat(timespec="milliseconds")
    return f"{when} ({ns // 1_000_000_000}.{ns % 1_000_000_000:09d})"
