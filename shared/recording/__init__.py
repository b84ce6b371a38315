"""MCAP recordings of everything the services publish and every query/reply exchange.

- :mod:`~sensorimotor.recording.writer`: :class:`RecordingWriter` (one channel per key
  expression with its JSON Schema, flushed at least every second, rotation without gaps).
- :mod:`~sensorimotor.recording.reader`: :func:`open_recording`, :class:`McapScan`
  (reads files without a footer or with damaged records).
- :mod:`~sensorimotor.recording.recovery`: :func:`recover` (a finished copy of what is
  readable).
- :mod:`~sensorimotor.recording.info`: :func:`summarize` (like ``mcap info``).
- :mod:`~sensorimotor.recording.compare`: :func:`compare` (replies within rtol/atol).

No network I/O here; the recorder service lives in ``sensorimotor_services.recorder``.
"""

from sensorimotor.recording.errors import (
    AmbiguousRecordingError,
    CorruptMessageError,
    InvalidMessageError,
    InvalidMetadataError,
    InvalidRecordingOptionError,
    NotARecordingError,
    RecordingError,
    RecordingNotFoundError,
    TruncatedRecordingError,
    WriterClosedError,
)
from sensorimotor.recording.reader import (
    McapScan,
    RecordedMessage,
    Recording,
    iter_messages,
    open_recording,
    resolve_parts,
)
from sensorimotor.recording.recovery import RecoveryReport, recover
from sensorimotor.recording.schemas import MessageSchema, TopicSchemas, load_schema_dir
from sensorimotor.recording.writer import (
    Compression,
    RecordingWriter,
    Rotation,
    WriterOptions,
    time_msg,
)

__all__ = [
    "AmbiguousRecordingError", "Compression", "CorruptMessageError", "InvalidMessageError",
    "InvalidMetadataError", "InvalidRecordingOptionError", "McapScan", "MessageSchema",
    "NotARecordingError", "RecordedMessage", "Recording", "RecordingError", "RecoveryReport",
    "RecordingNotFoundError", "RecordingWriter", "Rotation", "TopicSchemas",
    "TruncatedRecordingError", "WriterClosedError", "WriterOptions", "iter_messages",
    "load_schema_dir", "open_recording", "recover", "resolve_parts", "time_msg",
]
