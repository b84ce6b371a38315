"""Which schema of ``schemas/`` describes each key expression the recorder sees.

One rule per published message type, built from :class:`Keys` (the one place keys
are spelled); the first including rule wins, and topics no rule names are recorded
with the permissive ``sensorimotor.AnyObject`` schema. A service that publishes a new
stream adds one line to :func:`topic_rules`.
"""

from __future__ import annotations

from sensorimotor.recording import MessageSchema, TopicSchemas
from sensorimotor.service import messages
from sensorimotor.service.keys import Keys


def topic_rules(keys: Keys) -> tuple[tuple[str, str], ...]:
    """(key expression, schema name in ``schemas/``) of every published message type."""
    return (
        (keys.exchange_any(), "exchange"),
        (keys.http_exchange(), "http-exchange"),
        (keys.arm_state("*"), "arm-state"),
        (keys.arm_joint_command("*"), "arm-joint-command"),
        (keys.arm_joint_rejected("*"), "arm-joint-rejection"),
        (keys.camera_image("*"), "camera-image"),
        (keys.scene_hand(), "hand-truth"),
        (keys.vision_objects("*"), "vision-objects"),
        (keys.attention_fingertips("*"), "fingertips"),
        (keys.attention_posture("*"), "hand-posture"),
    )


def channel_schema(name: str) -> MessageSchema:
    """Schema ``name`` bundled into one self-contained document (no external ``$ref``)."""
    schema = messages.bundled_schema(name)
    return MessageSchema(f"sensorimotor.{name}", schema)


def topic_schemas(keys: Keys) -> TopicSchemas:
    """The resolver the recorder's writer uses for the namespace of ``keys``."""
    return TopicSchemas((pattern, channel_schema(name)) for pattern, name in topic_rules(keys))


INPUT_TOPICS: tuple[str, ...] = ()
"""Key expressions (under the namespace) of streams that ``sensorimotor replay`` always
publishes again, comparing what the services publish in answer. Empty by default: the
one input stream today, ``camera/*/image``, is answered by vision and attention, whose
answers depend on the models trained where the replay runs and on which frames they had
time for, so comparing them is opt-in (``replay --input 'camera/*/image'``)."""
