"""The vision service against real processes: the table camera's toys named and located, frames
dropped newest-wins with counters, the detect and latest queryables, its HTTP routes; the
frame slot and the trained-model holder on their own."""

from __future__ import annotations

import json
import threading
import time

import httpx
import numpy as np
import pytest
import zenoh
from samples import Samples  # tests/services/
from trained_models import small_models_env

from sensorimotor.service import messages
from sensorimotor.service.client import query
from sensorimotor.service.errors import (
    InvalidMessageError,
    NotReadyError,
    ServiceUnavailableError,
)
from sensorimotor_services.frames import Frame, NewestFrames
from sensorimotor_services.gateway.sensor_models import VisionObjects
from sensorimotor_services.sensor_messages import stamp_ns, vec
from sensorimotor_services.trained import CACHE_ENV, Trained


@pytest.fixture(scope="module")
def vis(new_system, tools, tmp_path_factory):
    system = new_system(tmp_path_factory.mktemp("vision"))
    env = small_models_env(tmp_path_factory)  # one cache: the small model is trained once
    procs = []
    try:
        system.start_router()
        procs.append(tools.spawn("serve", "arm-sim", *system.common(), "--camera-rate", "5",
                                 "--hand-rate", "0", "--state-rate", "0"))
        procs.append(tools.spawn("serve", "vision", *system.common(), "--cameras",
                                 "table,burst", env=env))
        system.wait_alive("arm-sim", procs[0])
        system.wait_alive("vision", procs[1])
        system.start_gateway()
        system.objects = Samples(system.session, system.keys.vision_objects("table"))
        yield system
    finally:
        for process in reversed(procs):
            tools.stop(process)
        system.close()


def test_every_toy_is_named_and_located(vis):
    truth = query(vis.session, vis.keys.scene_objects())["objects"]
    message = vis.objects.wait(lambda m: len(m["objects"]) == len(truth))
    messages.validate("vision-objects", message)
    for toy in truth:
        seen = min(message["objects"], key=lambda d: np.linalg.norm(
            vec(d["position"]) - vec(toy["position"])))
        assert seen["class"] == toy["class"]
        assert np.linalg.norm(vec(seen["position"]) - vec(toy["position"])) < 6e-3
        assert seen["position"]["z"] == pytest.approx(0.625)
    counters = message["frames"]
    assert counters["processed"] >= 1 and counters["received"] >= counters["processed"]
    # capture to publication in ms: a figure, not a speed test (the bound only catches a
    # wrong unit or clock; a loaded 2-core machine can take seconds per frame)
    assert 0 < message["latency_ms"] < 60_000


def table_frame(vis) -> dict:
    """The next image of the table camera (taken after this call)."""
    after = time.time_ns()
    with Samples(vis.session, vis.keys.camera_image("table")) as images:
        return images.wait(lambda m: stamp_ns(m["timestamp"]) > after, timeout=30)


def test_a_burst_is_dropped_newest_wins_and_counted(vis):
    image = {**table_frame(vis), "camera": "burst"}
    burst = Samples(vis.session, vis.keys.vision_objects("burst"))
    key = vis.keys.camera_image("burst")
    for sequence in range(40):
        # BLOCK: Zenoh's default for put drops samples when its queue is full (seen on a busy
        # machine, the last frame included); here only the service may drop frames.
        vis.session.put(key, messages.dumps({**image, "sequence": sequence}),
                        congestion_control=zenoh.CongestionControl.BLOCK)
    last = burst.wait(lambda m: m["sequence"] == 39, timeout=60)
    frames = last["frames"]
    assert frames["dropped"] > 0, frames  # 40 frames back to back: most were replaced
    seen = [m["sequence"] for m in burst.messages]
    assert seen == sorted(seen) and len(seen) < 40
    counted = frames["processed"] + frames["dropped"] + frames["failed"]
    assert counted <= frames["received"]  # the rest is still in its slot or being processed
    burst.close()


def streamed_frame(vis) -> tuple[dict, dict]:
    """A table image (taken after this call) and the result the stream published for it.

    Not the stream's answer to one given image: the service skips frames when it lags
    (newest wins) and the camera drops them rather than block (CongestionControl.DROP), so
    any one frame may have no result. Whichever frame got one, seen here too, is taken."""
    after = time.time_ns()
    with Samples(vis.session, vis.keys.camera_image("table")) as images:
        def image_of(result: dict) -> dict | None:
            return next((m for m in list(images.messages) if m["sequence"] == result["sequence"]
                         and stamp_ns(m["timestamp"]) > after), None)
        streamed = vis.objects.wait(lambda m: image_of(m) is not None, timeout=60,
                                    since=vis.objects.mark())
        return image_of(streamed), streamed


def test_detect_answers_what_the_stream_publishes(vis):
    image, streamed = streamed_frame(vis)
    reply = query(vis.session, vis.keys.vision_detect(), image, timeout=30)
    # The same image through the query and the stream: the same objects. Confidences agree
    # to rounding only (seen 1e-7 apart: OpenCV's filters are not bitwise reproducible
    # across threads).
    assert len(reply["objects"]) == len(streamed["objects"])
    for a, b in zip(reply["objects"], streamed["objects"], strict=True):
        assert a["confidence"] == pytest.approx(b["confidence"], rel=1e-5)
        assert {**a, "confidence": 0} == {**b, "confidence": 0}
    for bad, where in (({**image, "data": image["data"][:-8]}, "data"),
                       ({**image, "encoding": "mono8", "step": 160}, "encoding"),
                       ({**image, "step": 100}, "step")):
        with pytest.raises(InvalidMessageError) as info:
            query(vis.session, vis.keys.vision_detect(), bad, timeout=30)
        assert info.value.where == where
    no_pose = {k: v for k, v in image.items() if k != "pose"}
    with pytest.raises(InvalidMessageError, match="intrinsics and pose"):
        query(vis.session, vis.keys.vision_detect(), no_pose, timeout=30)


def test_http_routes(vis):
    image = table_frame(vis)
    with httpx.Client(base_url=vis.url, timeout=30.0) as http:
        r = http.get("/v1/vision/table/objects")  # passed through: the response model holds
        assert r.status_code == 200 and VisionObjects.model_validate(r.json()).camera == "table"
        r = http.get("/v1/vision/attic/objects")
        assert r.status_code == 404 and "attic" in r.json()["error"]["message"]
        r = http.post("/v1/vision/detect", json=image)
        assert r.status_code == 200 and len(VisionObjects.model_validate(r.json()).objects) == 4
        r = http.post("/v1/vision/detect", json={**image, "width": "160"})
        assert r.status_code == 422 and r.json()["error"]["where"] == "width"
        r = http.post("/v1/vision/detect", json={**image, "data": "!!"})
        assert r.status_code == 422


def test_newest_frames_drop_what_waits_and_count_everything():
    taken, release, last = threading.Event(), threading.Event(), threading.Event()
    seen: list[str] = []

    def process(frame: Frame) -> bool:
        if frame.payload == b"0":
            taken.set()
            release.wait(10)
        seen.append(frame.payload.decode())
        if frame.payload == b"bad":  # the last frame offered ("b" comes after "a")
            last.set()
        return frame.payload != b"bad"

    frames = NewestFrames(process)
    frames.start(paused=True)
    frames.offer(Frame("a", b"early", 0))  # paused (e.g. untrained): waits in the slot...
    frames.offer(Frame("a", b"0", 0))  # ... and is replaced by the newer frame (dropped)
    frames.resume()
    assert taken.wait(5)  # the worker holds "0"
    for i in range(1, 6):
        frames.offer(Frame("a", str(i).encode(), 0))  # 1..4 are replaced by the next
    frames.offer(Frame("b", b"bad", 0))
    release.set()
    assert last.wait(10), f"the last frame was never processed (seen {seen})"
    frames.stop()  # joins the worker: it has counted the last frame by then
    assert seen == ["0", "5", "bad"]
    assert frames.counters() == {"received": 8, "processed": 2, "dropped": 5, "failed": 1}


def test_a_resume_before_the_start_is_kept():
    # a model loaded from the cache on the first frame can be ready while the stream is still
    # declaring its subscribers: start(paused=True) used to undo that resume for good
    done = threading.Event()
    frames = NewestFrames(lambda frame: done.set() or True)
    frames.resume()
    frames.start(paused=True)
    frames.offer(Frame("a", b"0", 0))
    assert done.wait(10), "the frame waits for a resume that already came"
    frames.stop()


def test_a_frame_finished_after_the_stop_publishes_nothing():
    from sensorimotor_services.frames import FrameStream

    stream = FrameStream(lambda frame: True, name="frames")
    with pytest.raises(RuntimeError, match="before start"):
        stream.publish("ns/x", {})
    stream.stop()
    stream.publish("ns/x", {})  # quietly nothing: the session is closing


def test_training_time_counts_from_the_start_not_from_construction(tmp_path, monkeypatch):
    # the attention service starts training on its first frame, maybe minutes after it
    # began: the 503 once said "122 s so far" for a model that took 11 s
    monkeypatch.setenv(CACHE_ENV, str(tmp_path))
    gate = threading.Event()
    model = Trained("test", {"n": 3}, lambda: gate.wait(10) and {}, lambda m, f: None,
                    lambda f: {})
    now = [1000.0]  # a clock that moves only when told (the training thread reads it too)
    monkeypatch.setattr("sensorimotor_services.trained.time.monotonic", lambda: now[0])
    model.start()
    now[0] = 1003.0
    try:
        with pytest.raises(ServiceUnavailableError, match=r"\(3 s so far\)"):
            model.get()
    finally:
        monkeypatch.undo()
        gate.set()
        model.ready.wait(10)


def test_trained_model_is_unavailable_until_ready_then_cached(tmp_path, monkeypatch):
    monkeypatch.setenv(CACHE_ENV, str(tmp_path))
    gate = threading.Event()
    calls = []

    def train():
        gate.wait(10)
        calls.append(1)
        return {"weights": [1, 2]}

    def save(model, folder):
        (folder / "m.json").write_text(json.dumps(model))

    def load(folder):
        return json.loads((folder / "m.json").read_text())

    first = Trained("test", {"n": 1}, train, save, load)
    with pytest.raises(NotReadyError, match="first request"):
        first.get()
    first.start()
    first.start()  # once only
    with pytest.raises(NotReadyError, match="still training"):
        first.get()
    gate.set()
    assert first.ready.wait(10) and first.get() == {"weights": [1, 2]}
    second = Trained("test", {"n": 1}, train, save, load)
    second.start()
    assert second.ready.wait(10) and second.get() == {"weights": [1, 2]}
    assert calls == [1] and second.source.startswith("cache")
    other = Trained("test", {"n": 2}, lambda: (_ for _ in ()).throw(ValueError("no data")),
                    save, load)
    other.start()
    assert other.ready.wait(10)
    with pytest.raises(ServiceUnavailableError, match="no data"):
        other.get()


def test_a_frame_whose_processing_raises_counts_as_failed_and_the_worker_goes_on():
    done = threading.Event()

    def process(frame: Frame) -> bool:
        if frame.key == "a":
            raise ValueError("a bug in processing")
        done.set()
        return True

    frames = NewestFrames(process)
    frames.start()  # not paused: the default
    frames.offer(Frame("a", b"0", 0))
    frames.offer(Frame("b", b"1", 0))
    assert done.wait(10), "the worker ended with the frame that raised (or never started)"
    frames.stop()
    assert frames.counters() == {"received": 2, "processed": 1, "dropped": 0, "failed": 1}


def test_a_message_counts_its_own_frame_as_processed():
    from sensorimotor_services.frames import FrameStream

    seen, done = [], threading.Event()

    def process(frame: Frame) -> bool:
        seen.append(stream.counters_with_current())
        done.set()
        return True

    stream = FrameStream(process, name="frames")
    stream.frames.start()
    stream.frames.offer(Frame("a", b"0", 0))
    assert done.wait(10)
    stream.stop()
    assert seen == [{"received": 1, "processed": 1, "dropped": 0, "failed": 0}]
    assert stream.counters()["processed"] == 1  # counted once, after the message


def test_latest_of_a_watched_camera_is_not_yet_and_no_camera_named_watches_all():
    from sensorimotor.service.config import ZenohSettings
    from sensorimotor_services.vision.service import VisionService
    from sensorimotor_services.vision.settings import VisionSettings

    service = VisionService(ZenohSettings(connect=()), VisionSettings(cameras="table, burst"))
    assert service.watched_cameras() == ["table", "burst"]
    assert "no frame of camera 'burst' processed yet" in service.no_result("burst",
                                                                           "frame").message
    assert service.no_result("attic", "frame").message.endswith(
        "watches no camera named 'attic'; it watches: table, burst")
    every = VisionService(ZenohSettings(connect=()), VisionSettings(cameras=""))
    assert every.watched_cameras() == ["*"]
    assert "processed yet" in every.no_result("attic", "frame").message


def test_the_models_cache_key_is_what_shapes_it_and_nothing_else():
    from sensorimotor_services.vision.settings import VisionSettings

    base = VisionSettings().recipe()
    assert base["code"]  # the training code's digest
    for change in ({"train_views_per_class": 3}, {"seed": 1}, {"camera_width": 80},
                   {"camera_height": 60}, {"camera_fov_deg": 50.0}, {"camera_distance": 0.5}):
        assert VisionSettings(**change).recipe() != base, change
    for change in ({"cameras": "burst"}, {"table_height": 0.7}):  # used after training
        assert VisionSettings(**change).recipe() == base, change


def test_a_frame_stamped_in_the_future_is_given_no_negative_latency(vis):
    image = {**table_frame(vis), "camera": "burst", "sequence": 1000,
             "timestamp": messages.stamp(time.time_ns() + 3600 * 10**9)}
    with Samples(vis.session, vis.keys.vision_objects("burst")) as burst:
        vis.session.put(vis.keys.camera_image("burst"), messages.dumps(image),
                        congestion_control=zenoh.CongestionControl.BLOCK)
        reply = burst.wait(lambda m: m["sequence"] == 1000, timeout=60)
    assert reply["latency_ms"] == 0.0 and reply["timestamp"] == image["timestamp"]
