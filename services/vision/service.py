"""The vision service: camera images in, recognised and located objects out.

Keys (``<ns>`` the namespace, ``<camera>`` a watched camera, default ``table``):

===============================  ===========================================  ==========
key                              what (schemas)                               kind
===============================  ===========================================  ==========
``<ns>/camera/<camera>/image``   RGB frames with intrinsics and pose          subscribed
``<ns>/vision/<camera>/objects`` class, confidence, ROI, fixation, position   published
``<ns>/vision/<camera>/latest``  none -> the last vision-objects (404: none)  queryable
``<ns>/vision/detect``           camera-image -> vision-objects               queryable
===============================  ===========================================  ==========

Frames are taken newest first from a one-frame slot per camera
(:class:`~sensorimotor_services.frames.FrameStream`): when the pipeline is slower than
the camera, older frames are dropped and counted (``frames`` in every message). Until
the model is trained (or loaded) frames are dropped too and ``detect`` answers 503. A
frame's camera is the one its key names; a frame whose ``camera`` field names another is
refused (counted as failed). ``latest`` ignores any payload.
"""

from __future__ import annotations

import time
from typing import Any

from sensorimotor.errors import SensorimotorError
from sensorimotor.service import keys as K
from sensorimotor.service import messages
from sensorimotor.service.base import Request
from sensorimotor.service.config import ZenohSettings
from sensorimotor.service.errors import InvalidMessageError
from sensorimotor.vision.tabletop import TabletopDetection, TabletopVision
from sensorimotor_services.frames import (
    Frame,
    FrameStream,
    FrameStreamService,
    camera_image,
)
from sensorimotor_services.sensor_messages import decode_image, stamp_ns, vector3
from sensorimotor_services.trained import Trained
from sensorimotor_services.vision import training
from sensorimotor_services.vision.settings import VisionSettings


def detection_message(d: TabletopDetection) -> dict[str, Any]:
    return {"class": d.class_name, "confidence": d.confidence, "roi": list(d.roi),
            "fixation": {"u": d.fixation[0], "v": d.fixation[1]},
            "centroid": {"u": d.centroid[0], "v": d.centroid[1]}, "area": d.area,
            "position": vector3(d.position), "height": d.height}


class VisionService(FrameStreamService):
    """Service ``vision`` (see the module documentation)."""

    name = K.VISION_SERVICE

    def __init__(self, zenoh_settings: ZenohSettings, settings: VisionSettings | None = None):
        super().__init__(zenoh_settings)
        self.settings = settings or VisionSettings()
        s = self.settings
        self.model: Trained[TabletopVision] = Trained(
            "vision", s.recipe(), lambda: training.train(s),
            lambda model, path: model.save(path), TabletopVision.load, s.model_dir)
        self.stream = FrameStream(self._process, name="vision-frames")

    def describe(self) -> str:
        return f"cameras {self.settings.cameras}, table at z = {self.settings.table_height} m"

    def setup(self) -> None:
        k = self.keys
        self.queryable(k.vision_detect(), self.detect, operation=K.OP_DETECT,
                       request_schema="camera-image", reply_schema="vision-objects")
        self.queryable(k.vision_latest("*"), self.latest, operation=K.OP_LATEST, parse=False,
                       reply_schema="vision-objects")
        self.stream.start(self.session, [k.camera_image(camera)
                                         for camera in self.watched_cameras()])
        self.model.start(on_ready=lambda _model: self.stream.resume())

    # -- streams ----------------------------------------------------------------------------
    def _process(self, frame: Frame) -> bool:
        try:
            message = camera_image(frame, self.keys)
            if message["encoding"] != "rgb8":
                raise InvalidMessageError("the vision service needs rgb8 images",
                                          where="encoding")
            reply = self._recognise(message)
        except SensorimotorError as exc:  # ServiceError is one too
            self.log.warning("dropped a frame of %s: %s", frame.key, exc)
            return False
        camera = message["camera"]
        reply["frames"] = self.stream.counters_with_current()
        reply["latency_ms"] = max((time.time_ns() - stamp_ns(reply["timestamp"])) / 1e6, 0.0)
        if self.options.validate_replies:
            messages.validate("vision-objects", reply)
        self.stream.keep(camera, reply)
        self.stream.publish(self.keys.vision_objects(camera), reply)
        return True

    def _recognise(self, message: dict[str, Any]) -> dict[str, Any]:
        image = decode_image(message, need_camera=True)
        vision = self.model.get()
        detections = vision.detect(image.pixels, image.intrinsics, image.rotation,
                                   image.position, self.settings.table_height)
        return {"timestamp": message["timestamp"], "camera": message["camera"],
                "sequence": message["sequence"],
                "objects": [detection_message(d) for d in detections]}

    # -- queryables -------------------------------------------------------------------------
    def detect(self, request: Request) -> dict[str, Any]:
        """Recognise the objects of the image sent with the query."""
        if request.body["encoding"] != "rgb8":
            raise InvalidMessageError("the vision service needs rgb8 images", where="encoding")
        return self._recognise(request.body)

    def latest(self, request: Request) -> dict[str, Any]:
        """The last result of the queried camera; the payload, if any, is ignored."""
        camera = self.keys.camera_of_key(request.key, "vision")
        reply = self.stream.latest(camera)
        if reply is None:
            self.model.get()  # 503 while training
            raise self.no_result(camera, "frame")
        return reply
