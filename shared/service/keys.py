"""Every Zenoh key expression of sensorimotor, in one place.

All keys live under a namespace (default ``sensorimotor``) so that several
installations can share one router. Build them through a :class:`Keys` bound to
the namespace; never write a key by hand elsewhere::

    keys = Keys("sensorimotor")
    keys.psom_complete("puma-ik")      # 'sensorimotor/psom/puma-ik/complete'
    keys.alive("psom")                 # 'sensorimotor/alive/psom'

A new service adds its keys here as methods (and its operation names as
constants), next to the ones below.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from sensorimotor.service.errors import ConfigError

DEFAULT_NAMESPACE = "sensorimotor"

# Service names: the last chunk of their liveliness token and the first of their exchanges.
PSOM_SERVICE = "psom"
GATEWAY_SERVICE = "gateway"
ARM_SIM_SERVICE = "arm-sim"
VISION_SERVICE = "vision"
ATTENTION_SERVICE = "attention"

# Operations of the PSOM server (the last chunk of its keys, and of its exchange keys).
OP_MODELS = "models"
OP_COMPLETE = "complete"
OP_COMPLETE_BATCH = "complete-batch"
OP_MODEL_GET = "info"
OP_MODEL_PUT = "put"
OP_MODEL_DELETE = "delete"
PSOM_MODEL_OPERATIONS = (OP_COMPLETE, OP_COMPLETE_BATCH, OP_MODEL_GET, OP_MODEL_PUT,
                         OP_MODEL_DELETE)

# Operations of the arm simulator, the vision and the attention services.
OP_ARMS = "arms"
OP_ARM_INFO = "info"
OP_ARM_CURRENT = "current"
OP_ARM_FK = "fk"
OP_ARM_MOVE = "move"
OP_SCENE_OBJECTS = "objects"
OP_DETECT = "detect"
OP_LOCATE = "locate"
OP_LATEST = "latest"

_CHUNK = r"[A-Za-z0-9_][A-Za-z0-9_.\-]*"
_NAMESPACE_RE = re.compile(rf"^{_CHUNK}(/{_CHUNK})*$")
NAME_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.\-]{0,63}$"
"""What a service or model name may look like: one key chunk, no wildcard, at most 64 characters."""
_NAME_RE = re.compile(NAME_PATTERN)


def check_namespace(namespace: str) -> str:
    """Return ``namespace`` if it is a valid key prefix (chunks of letters, digits, ``_.-``)."""
    if not isinstance(namespace, str) or not _NAMESPACE_RE.fullmatch(namespace):
        raise ConfigError(
            f"namespace {namespace!r} is not a valid key prefix: use letters, digits, '_', '.', "
            "'-' in one or more '/'-separated chunks, with no wildcard")
    return namespace


def is_valid_name(name: str) -> bool:
    """Whether ``name`` can be a model or service name (see :data:`NAME_PATTERN`)."""
    return isinstance(name, str) and bool(_NAME_RE.fullmatch(name))  # ("$" matches before
    # a final newline: match() took "puma\n")


@dataclass(frozen=True)
class Keys:
    """The key expressions of one namespace."""

    namespace: str = DEFAULT_NAMESPACE

    def __post_init__(self) -> None:
        check_namespace(self.namespace)

    def _k(self, *chunks: str) -> str:
        return "/".join((self.namespace, *chunks))

    # -- everything, liveliness, exchanges -------------------------------------------------
    def everything(self) -> str:
        """Every key of the namespace (what a recorder subscribes to)."""
        return self._k("**")

    def alive(self, service: str) -> str:
        """Liveliness token of ``service``."""
        return self._k("alive", service)

    def alive_any(self) -> str:
        """Liveliness tokens of every service."""
        return self._k("alive", "*")

    def service_of_alive_key(self, key: str) -> str | None:
        """The service name of a liveliness key, or None if ``key`` is not one."""
        prefix = self._k("alive", "")
        rest = key[len(prefix):] if key.startswith(prefix) else ""
        return rest if rest and "/" not in rest else None

    def exchange(self, service: str, operation: str) -> str:
        """Where ``service`` publishes each query/reply exchange of ``operation``."""
        return self._k("exchange", service, operation)

    def exchange_any(self) -> str:
        """Every query/reply exchange of every service."""
        return self._k("exchange", "**")

    def http_exchange(self) -> str:
        """Where the gateway publishes each HTTP request/response it served."""
        return self._k("gateway", "http")

    # -- PSOM server -------------------------------------------------------------------------
    def psom_models(self) -> str:
        """Queryable: list the served models."""
        return self._k("psom", OP_MODELS)

    def psom_model_op(self, model: str, operation: str) -> str:
        """Queryable of one model: ``operation`` is one of :data:`PSOM_MODEL_OPERATIONS`."""
        return self._k("psom", model, operation)

    def psom_complete(self, model: str) -> str:
        return self.psom_model_op(model, OP_COMPLETE)

    def psom_complete_batch(self, model: str) -> str:
        return self.psom_model_op(model, OP_COMPLETE_BATCH)

    def psom_model_get(self, model: str) -> str:
        return self.psom_model_op(model, OP_MODEL_GET)

    def psom_model_put(self, model: str) -> str:
        return self.psom_model_op(model, OP_MODEL_PUT)

    def psom_model_delete(self, model: str) -> str:
        return self.psom_model_op(model, OP_MODEL_DELETE)

    def psom_any_model(self, operation: str) -> str:
        """What the PSOM server declares for ``operation``: every model at once."""
        return self._k("psom", "*", operation)

    def psom_model_of_key(self, key: str) -> str:
        """The model chunk of a PSOM model key (it may be a wildcard; the caller checks)."""
        prefix = self._k("psom", "")
        rest = key[len(prefix):] if key.startswith(prefix) else ""
        return rest.split("/", 1)[0]

    # -- arm simulator -----------------------------------------------------------------------
    def arms(self) -> str:
        """Queryable: describe every simulated arm (``arm-list``)."""
        return self._k(OP_ARMS)

    def arm_op(self, arm: str, operation: str) -> str:
        """Queryable of one arm: ``info``, ``current``, ``fk`` or ``move``."""
        return self._k("arm", arm, operation)

    def arm_any(self, operation: str) -> str:
        """What the simulator declares for ``operation``: every arm at once."""
        return self._k("arm", "*", operation)

    def arm_of_key(self, key: str) -> str:
        """The arm chunk of an arm key."""
        prefix = self._k("arm", "")
        rest = key[len(prefix):] if key.startswith(prefix) else ""
        return rest.split("/", 1)[0]

    def arm_joint_command(self, arm: str) -> str:
        """Subscribed by the simulator: target joints (``arm-joint-command``)."""
        return self._k("arm", arm, "joints", "cmd")

    def arm_joint_rejected(self, arm: str) -> str:
        """Published by the simulator for each refused joint command."""
        return self._k("arm", arm, "joints", "rejected")

    def arm_state(self, arm: str) -> str:
        """Published by the simulator at its state rate (``arm-state``)."""
        return self._k("arm", arm, "state")

    def scene_objects(self) -> str:
        """Queryable: ground truth of the toys on the table (``scene-objects``)."""
        return self._k("scene", OP_SCENE_OBJECTS)

    def scene_hand(self) -> str:
        """Published with each hand image: the posture rendered (``hand-truth``)."""
        return self._k("scene", "hand")

    def camera_image(self, camera: str) -> str:
        """Published by the simulator's cameras (``camera-image``)."""
        return self._k("camera", camera, "image")

    # -- vision and attention ----------------------------------------------------------------
    def vision_objects(self, camera: str) -> str:
        """Published by the vision service for each processed frame (``vision-objects``)."""
        return self._k("vision", camera, "objects")

    def vision_latest(self, camera: str) -> str:
        """Queryable: the last ``vision-objects`` of ``camera``."""
        return self._k("vision", camera, OP_LATEST)

    def vision_detect(self) -> str:
        """Queryable: recognise the objects of one ``camera-image`` sent with the query."""
        return self._k("vision", OP_DETECT)

    def attention_fingertips(self, camera: str) -> str:
        """Published by the attention service for each processed hand image."""
        return self._k("attention", camera, "fingertips")

    def attention_posture(self, camera: str) -> str:
        """Published by the attention service: the hand posture of each processed image."""
        return self._k("attention", camera, "posture")

    def attention_latest(self, camera: str) -> str:
        """Queryable: the last fingertips and posture of ``camera``."""
        return self._k("attention", camera, OP_LATEST)

    def attention_locate(self) -> str:
        """Queryable: fingertips and posture of one hand ``camera-image`` sent with the query."""
        return self._k("attention", OP_LOCATE)

    def camera_of_key(self, key: str, service: str) -> str:
        """The camera chunk of a ``<ns>/<service>/<camera>/...`` key."""
        prefix = self._k(service, "")
        rest = key[len(prefix):] if key.startswith(prefix) else ""
        return rest.split("/", 1)[0]
