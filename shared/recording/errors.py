"""Errors of the recording package (root: :class:`sensorimotor.errors.SensorimotorError`)."""

from __future__ import annotations

from pathlib import Path

from sensorimotor.errors import InvalidInputError, SensorimotorError


class RecordingError(SensorimotorError):
    """Root of the errors raised while writing or reading MCAP recordings."""


class NotARecordingError(RecordingError):
    """The file does not start with the MCAP magic bytes, so it is not an MCAP file."""

    def __init__(self, path: str | Path, detail: str = "") -> None:
        self.path = Path(path)
        extra = f" ({detail})" if detail else ""
        super().__init__(
            f"{self.path} is not an MCAP recording{extra}; pass a file written by "
            "'sensorimotor record' or another MCAP writer")


class RecordingNotFoundError(RecordingError, FileNotFoundError):
    """The recording file (or, for a rotated set, any of its parts) does not exist."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        super().__init__(f"no recording at {self.path}; check the path")


class AmbiguousRecordingError(RecordingError):
    """A file of the name and the rotated parts of a recording of the same name both exist:
    which one is meant cannot be told."""

    def __init__(self, path: str | Path, parts: list[Path]) -> None:
        self.path = Path(path)
        super().__init__(
            f"both {self.path} and the parts of a rotated recording of that name "
            f"({parts[0].name} ...) exist: pass one part's name, or move one of them away")


class TruncatedRecordingError(RecordingError):
    """The file ends without a footer; only its complete chunks can be read.

    Raised only by readers asked for a complete file (``require_complete=True``);
    the default readers recover the complete chunks instead.
    """

    def __init__(self, path: str | Path, offset: int) -> None:
        self.path = Path(path)
        self.offset = offset
        super().__init__(
            f"{self.path} has no footer (the recorder was killed?); its records end "
            f"at byte {offset}. Run 'sensorimotor recordings recover {self.path}' to "
            "write a complete copy of every complete chunk")


class WriterClosedError(RecordingError):
    """A message was written after the writer was closed."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        super().__init__(f"the recording {self.path} is already finished; open a new writer")


class InvalidRecordingOptionError(RecordingError, InvalidInputError):
    """A writer or rotation option is out of range; the message names the option."""


class InvalidMessageError(RecordingError, InvalidInputError):
    """A message given to :meth:`RecordingWriter.write` cannot be recorded as given (a time
    stamp that is not an integer in [0, 2**64), a topic that is not UTF-8 text); the message
    names the field. Nothing was written: the writer stays usable."""


class InvalidMetadataError(RecordingError, InvalidInputError):
    """A metadata record cannot be written (a value that is not JSON, a name or key that is
    not UTF-8 text); the message names the record and the key. Nothing was written."""


class CorruptMessageError(RecordingError, ValueError):
    """A recorded message's payload is not the JSON its channel says (a damaged file: e.g. a
    flipped opcode made another record read as a message). A ``ValueError``, as the JSON
    error it replaces."""

    def __init__(self, topic: str, sequence: int, detail: str) -> None:
        self.topic = topic
        self.sequence = sequence
        super().__init__(
            f"message #{sequence} on {topic!r} is not JSON ({detail}): the recording is "
            "damaged; 'sensorimotor recordings info' shows what else it lost")
