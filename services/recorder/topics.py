"""Which schema of ``schemas/`` describes each key expression the recorder sees.

One rule per published message type, in Zenoh key-expression syntax relative to
the namespace; the first including rule wins, and topics no rule names are
recorded with the permissive ``sensorimotor.AnyObject`` schema. A service that
publishes a new stream adds one line to :data:`TOPIC_RULES`.
"""

from __future__ import annotations

from sensorimotor.recording import MessageSchema, TopicSchemas
from sensorimotor.service import messages
from sensorimotor.service.keys import Keys

TOPIC_RULES: tuple[tuple[str, str], ...] = (
    # (key expression under the namespace, schema name in schemas/)
    ("exchange/**", "exchange"),
    ("gateway/http", "http-exchange"),
    ("arm/*/state", "arm-state"),
    ("arm/*/joints/cmd", "arm-joint-command"),
    ("arm/*/joints/rejected", "arm-joint-rejection"),
    ("camera/*/image", "camera-image"),
    ("scene/hand", "hand-truth"),
    ("vision/*/objects", "vision-objects"),
    ("attention/*/fingertips", "fingertips"),
    ("attention/*/posture", "hand-posture"),
)


def channel_schema(name: str) -> MessageSchema:
    """Schema ``name`` bundled into one self-contained document (no external ``$ref``)."""
    schema = messages.bundled_schema(name)
    return MessageSchema(f"sensorimotor.{name}", schema)


def topic_schemas(keys: Keys) -> TopicSchemas:
    """The resolver the recorder's writer uses for the namespace of ``keys``."""
    return TopicSchemas((f"{keys.namespace}/{pattern}", channel_schema(name))
                        for pattern, name in TOPIC_RULES)

INPUT_TOPICS: tuple[str, ...] = ()
"""Key expressions (under the namespace) of streams that are inputs of the services, e.g.
camera images: ``sensorimotor replay`` publishes them again and compares what the services
publish in answer. A service that consumes a stream adds its key here."""
