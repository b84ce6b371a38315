"""The attention service: hand images -> fingertips (zoom cascade) -> posture (PSOM server).

Keys (``<ns>`` the namespace, ``<camera>`` a watched hand camera, default ``hand``):

==================================  ==========================================  ==========
key                                 what (schemas)                              kind
==================================  ==========================================  ==========
``<ns>/camera/<camera>/image``      mono8 hand images (camera-image)            subscribed
``<ns>/attention/<camera>/fingertips`` the five fingertips (fingertips)          published
``<ns>/attention/<camera>/posture`` open, fist, grip, roll, pitch (hand-posture) published
``<ns>/attention/<camera>/latest``  none -> the last of both (attention-locate-reply) queryable
``<ns>/attention/locate``           camera-image -> attention-locate-reply      queryable
==================================  ==========================================  ==========

The zoom cascade is trained (or loaded from the cache) when the first hand image or
``locate`` query arrives, not at start: a system whose hand camera is off never pays for
it. The posture comes from a completion query to the PSOM server's ``hand-posture`` model
with the fingertips it embeds (found from the model's dimension names,
``<finger>_u``/``<finger>_v``). When that model is not served (or the PSOM server is
absent) the fingertips are still published and the posture message says why it has none.
Frames are taken newest first (:class:`~sensorimotor_services.frames.FrameStream`); a
frame's camera is the one its key names, and a frame whose ``camera`` field names another
is refused (counted as failed). An image whose foreground (pixels above the background) covers
far less or far more of it than the training hands' did, a blank frame or noise, is refused
with ``no_hand`` (422; on the stream: counted as failed) instead of given guessed fingertips.
``latest`` ignores any payload.
"""

from __future__ import annotations

import re
import threading
import time
from typing import Any

import numpy as np

from sensorimotor.errors import SensorimotorError
from sensorimotor.hand import FINGERS, POSTURE_NAMES
from sensorimotor.service import keys as K
from sensorimotor.service import messages
from sensorimotor.service.base import Request
from sensorimotor.service.client import query
from sensorimotor.service.config import ZenohSettings
from sensorimotor.service.errors import InvalidMessageError, NotFoundError, ServiceError
from sensorimotor.zoom import ZoomCascade
from sensorimotor_services.attention import training
from sensorimotor_services.attention.settings import AttentionSettings
from sensorimotor_services.frames import (
    Frame,
    FrameStream,
    FrameStreamService,
    camera_image,
    camera_list,
)
from sensorimotor_services.sensor_messages import decode_image, stamp_ns
from sensorimotor_services.trained import Trained


class NoHandError(InvalidMessageError):
    """The image is not like the hand images the cascade learnt from (blank, all bright,
    noise): its fingertips would be guesses."""

    code = "no_hand"


_TIP_DIM = re.compile(rf"^({'|'.join(FINGERS)})_(u|v)$")
MODEL_RETRY_S = 5.0


def posture_query(dims: list[str], tips: np.ndarray) -> dict[str, Any]:
    """The named completion query giving the model's fingertip dimensions from ``tips`` (5, 2).

    Raises
    ------
    InvalidMessageError
        The model has no ``<finger>_u`` / ``<finger>_v`` dimension.
    """
    given = {}
    for dim in dims:
        match = _TIP_DIM.match(dim)
        if match:
            given[dim] = float(tips[FINGERS.index(match.group(1)), "uv".index(match.group(2))])
    if not given:
        raise InvalidMessageError(f"the posture model has no fingertip dimensions "
                                  f"(<finger>_u/_v) among {dims}")
    return {"given": given}


def not_served(model: str, code: str) -> str:
    """Why a frame has no posture while the PSOM server does not serve ``model``."""
    return f"the PSOM server does not serve {model!r} ({code}); fingertips only"


def _refuse_without_hand(cascade: ZoomCascade, pixels: np.ndarray) -> None:
    """Raise :class:`NoHandError` unless the image's foreground is like the training hands'."""
    fractions, accepted = cascade.foreground(pixels[None])
    if not accepted[0]:
        lo, hi = cascade.foreground_range_
        raise NoHandError(f"no hand in the image: {fractions[0]:.1%} of its pixels are "
                          f"foreground, a hand before a black background covers {lo:.1%} to "
                          f"{hi:.1%}", where="data")


class AttentionService(FrameStreamService):
    """Service ``attention`` (see the module documentation)."""

    name = K.ATTENTION_SERVICE

    def __init__(self, zenoh_settings: ZenohSettings,
                 settings: AttentionSettings | None = None) -> None:
        super().__init__(zenoh_settings)
        self.settings = settings or AttentionSettings()
        s = self.settings
        self.model: Trained[ZoomCascade] = Trained(
            "attention", s.recipe(), lambda: training.train(s), training.save, training.load,
            s.model_dir)
        self.stream = FrameStream(self._process, name="attention-frames", on_frame=self._begin)
        # The posture model's dimensions, looked up by the first caller; the lock makes
        # callers arriving during the look-up wait for its answer (frames and queries run on
        # several threads).
        self._dims_lock = threading.Lock()
        self._dims: list[str] | None = None
        self._dims_error = ""
        self._dims_checked = -1e9

    def describe(self) -> str:
        return f"cameras {self.settings.cameras}, posture model {self.settings.posture_model}"

    def setup(self) -> None:
        k = self.keys
        self.queryable(k.attention_locate(), self.locate, operation=K.OP_LOCATE,
                       request_schema="camera-image", reply_schema="attention-locate-reply")
        self.queryable(k.attention_latest("*"), self.latest, operation=K.OP_LATEST, parse=False,
                       reply_schema="attention-locate-reply")
        self.stream.start(self.session, [k.camera_image(camera)
                                         for camera in camera_list(self.settings.cameras)])

    def _begin(self) -> None:
        """Start obtaining the cascade (once): on the first frame or query."""
        self.model.start(on_ready=lambda _model: self.stream.resume())

    # -- streams ----------------------------------------------------------------------------
    def _process(self, frame: Frame) -> bool:
        try:
            message = camera_image(frame, self.keys)
            reply = self._locate(message)
        except (ServiceError, SensorimotorError) as exc:
            self.log.warning("dropped a hand image of %s: %s", frame.key, exc)
            return False
        camera = message["camera"]
        counters = self.stream.counters_with_current()
        now = time.time_ns()
        for part in ("fingertips", "posture"):
            reply[part]["frames"] = counters
            reply[part]["latency_ms"] = max((now - stamp_ns(message["timestamp"])) / 1e6, 0.0)
        if self.options.validate_replies:
            messages.validate("attention-locate-reply", reply)
        self.stream.keep(camera, reply)
        self.stream.publish(self.keys.attention_fingertips(camera), reply["fingertips"])
        self.stream.publish(self.keys.attention_posture(camera), reply["posture"])
        return True

    # -- the work ---------------------------------------------------------------------------
    def _locate(self, message: dict[str, Any]) -> dict[str, Any]:
        if message["encoding"] != "mono8":
            raise InvalidMessageError("the attention service needs mono8 hand images",
                                      where="encoding")
        cascade = self.model.get()
        image = decode_image(message)
        if image.pixels.shape != tuple(cascade.image_shape_):
            raise InvalidMessageError(f"hand images must be {cascade.image_shape_[1]} x "
                                      f"{cascade.image_shape_[0]} px, got {image.pixels.shape[1]}"
                                      f" x {image.pixels.shape[0]}", where="width")
        _refuse_without_hand(cascade, image.pixels)
        tips = np.asarray(cascade.predict(image.pixels[None]))[0]
        head = {"timestamp": message["timestamp"], "camera": message["camera"],
                "sequence": message["sequence"]}
        fingertips = {**head, "fingertips": [{"finger": f, "u": float(u), "v": float(v)}
                                             for f, (u, v) in zip(FINGERS, tips, strict=True)]}
        return {"fingertips": fingertips, "posture": {**head, **self._posture(tips)}}

    def _posture(self, tips: np.ndarray) -> dict[str, Any]:
        """The posture fields: by the PSOM server, or null with the reason."""
        model = self.settings.posture_model
        dims, why_not = self._model_dims()
        if dims is None:
            return {"model": model, "posture": None, "residual": None, "reason": why_not}
        try:
            reply = query(self.session, self.keys.psom_complete(model),
                          posture_query(dims, tips), timeout=self.settings.posture_timeout_s)
        except ServiceError as exc:
            if isinstance(exc, NotFoundError):
                with self._dims_lock:  # the model went away; look again later
                    self._dims = None
                    self._dims_checked = time.monotonic()
                    self._dims_error = not_served(model, exc.code)
            return {"model": model, "posture": None, "residual": None,
                    "reason": f"{exc.code}: {exc.message}"}
        values = reply["values"]
        return {"model": model, "residual": reply["residual"],
                "posture": {n: values[n] for n in POSTURE_NAMES if n in values}}

    def _model_dims(self) -> tuple[list[str] | None, str]:
        """The posture model's dimension names, or None and why not (asked once, again every
        few s while absent)."""
        with self._dims_lock:
            if self._dims is None and time.monotonic() - self._dims_checked >= MODEL_RETRY_S:
                self._look_up_dims()
            return self._dims, self._dims_error

    def _look_up_dims(self) -> None:
        """Ask the PSOM server for the posture model's dimensions (holding ``_dims_lock``)."""
        self._dims_checked = time.monotonic()
        model = self.settings.posture_model
        try:
            info = query(self.session, self.keys.psom_model_get(model), timeout=2.0)
            self._dims = list(info["dims"])
        except ServiceError as exc:
            self._dims_error = (not_served(model, exc.code) if exc.status == 404 else
                                f"the PSOM server did not answer ({exc.code}); fingertips only")
            self.log.warning("no hand posture: %s", self._dims_error)

    # -- queryables -------------------------------------------------------------------------
    def locate(self, request: Request) -> dict[str, Any]:
        """Fingertips and posture of the hand image sent with the query."""
        self._begin()
        return self._locate(request.body)

    def latest(self, request: Request) -> dict[str, Any]:
        """The last result of the queried camera; the payload, if any, is ignored."""
        camera = self.keys.camera_of_key(request.key, "attention")
        reply = self.stream.latest(camera)
        if reply is None:
            if self.model.ready.is_set():
                self.model.get()  # 503 if it could not be made
            raise self.no_result(camera, "hand image")
        return reply
