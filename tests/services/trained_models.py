"""The vision and attention services with small models, and a wait until they are made.

On a machine without a model cache both train first (the attention service on its first
frame) and answer 503 meanwhile; tests that send them queries and count a 5xx as a
failure start them with these small models in one cache per test session, feed them
frames (the arm simulator's cameras, e.g. ``--camera-rate 1 --hand-rate 1``) and wait
until each has published a result.
"""

from __future__ import annotations

import threading

from sensorimotor_services.trained import CACHE_ENV

SMALL_MODELS = {"SENSORIMOTOR_VISION_TRAIN_VIEWS_PER_CLASS": "10",
                "SENSORIMOTOR_ATTENTION_TRAIN_IMAGES": "120",
                "SENSORIMOTOR_ATTENTION_AUGMENT_TO": "360"}
"""The small models of every test that starts the vision or attention service (through
:func:`small_models_env`: one definition, one cache, so each is trained once a session)."""


def small_models_env(tmp_path_factory) -> dict[str, str]:
    """Environment for the vision and attention services: small models, one shared cache."""
    return {CACHE_ENV: str(tmp_path_factory.getbasetemp() / "model-cache"), **SMALL_MODELS}


def wait_models_ready(system, timeout: float = 240.0) -> None:
    """Until vision and attention each published a result: their models are made."""
    keys = [system.keys.vision_objects("table"), system.keys.attention_fingertips("hand")]
    events = {key: threading.Event() for key in keys}
    subscribers = [system.session.declare_subscriber(key, lambda _s, e=events[key]: e.set())
                   for key in keys]
    try:
        for key, event in events.items():
            assert event.wait(timeout), f"nothing on {key} within {timeout} s"
    finally:
        for subscriber in subscribers:
            subscriber.undeclare()
