"""Which JSON Schema describes the messages of a key expression.

A recording has one MCAP channel per key expression; each channel carries the JSON
Schema of its messages (schema encoding ``jsonschema``), taken from the project's
``schemas/`` folder. :class:`TopicSchemas` maps key expressions to schemas by
patterns in Zenoh syntax (``*`` one chunk, ``**`` any number of chunks), first
match wins. Topics no rule matches get :data:`ANY_OBJECT`, payloads that are not
JSON objects are wrapped as :data:`RAW_PAYLOAD` (base64 with ``contentEncoding``,
as Foxglove expects for binary data).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh

from sensorimotor.recording.errors import RecordingError


@dataclass(frozen=True)
class MessageSchema:
    """A named JSON Schema; ``name`` becomes the MCAP schema name (Foxglove shows it)."""

    name: str
    schema: Mapping[str, Any] = field(hash=False)

    def encoded(self) -> bytes:
        """The schema as the bytes of an MCAP Schema record (UTF-8 JSON)."""
        return json.dumps(self.schema, sort_keys=True, separators=(",", ":")).encode()


SchemaResolver = Callable[[str], "MessageSchema | None"]

ANY_OBJECT = MessageSchema("sensorimotor.AnyObject", {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "sensorimotor.AnyObject",
    "description": "A JSON object published on a key expression that has no schema in schemas/.",
    "type": "object",
})

RAW_PAYLOAD = MessageSchema("sensorimotor.RawPayload", {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "sensorimotor.RawPayload",
    "description": "A payload that is not a JSON object, kept byte for byte.",
    "type": "object",
    "properties": {
        "encoding": {"type": "string", "description": "Zenoh encoding of the payload"},
        "data": {"type": "string", "contentEncoding": "base64"},
    },
    "required": ["encoding", "data"],
    "additionalProperties": False,
})


class TopicSchemas:
    """Ordered rules ``(key-expression pattern, schema)``; the first including pattern wins.

    Parameters
    ----------
    rules : iterable of (str, MessageSchema)
        Patterns in Zenoh key-expression syntax, e.g. ``"sensorimotor/exchange/**"``.
    """

    def __init__(self, rules: Iterable[tuple[str, MessageSchema]] = ()) -> None:
        self._rules = [(zenoh.KeyExpr(pattern), schema) for pattern, schema in rules]
        self._cache: dict[str, MessageSchema | None] = {}

    def __call__(self, topic: str) -> MessageSchema | None:
        if topic not in self._cache:
            key = zenoh.KeyExpr(topic)
            self._cache[topic] = next(
                (schema for pattern, schema in self._rules if pattern.includes(key)), None)
        return self._cache[topic]


def load_schema_dir(directory: str | Path) -> dict[str, MessageSchema]:
    """Load every ``*.json`` JSON Schema of a folder.

    The name of each schema is its ``title`` when it has one, else the file stem.

    Returns
    -------
    dict
        File stem -> :class:`MessageSchema`.
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise RecordingError(f"no schema folder at {directory}; pass the repository's schemas/")
    schemas = {}
    for path in sorted(directory.glob("*.json")):
        try:
            doc = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise RecordingError(f"{path} is not valid JSON: {exc}") from exc
        schemas[path.stem] = MessageSchema(str(doc.get("title") or path.stem), doc)
    return schemas
