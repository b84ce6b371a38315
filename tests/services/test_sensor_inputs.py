"""What the vision and attention services take from their inputs: the camera from the key a
frame came on (not from its payload), only sane intrinsics K, and nothing from the payload of
a ``latest`` query."""

from __future__ import annotations

import base64
import copy
import json

import numpy as np
import pytest
import zenoh
from samples import Samples  # tests/services/
from test_attention_service import hand_image
from test_vision_service import table_frame
from trained_models import small_models_env, wait_models_ready

from sensorimotor.service import messages
from sensorimotor.service.client import query
from sensorimotor.service.errors import InvalidMessageError, NotFoundError, ServiceError
from sensorimotor_services.sensor_messages import decode_image


@pytest.fixture(scope="module")
def inputs(new_system, tools, tmp_path_factory):
    """Arm simulator (both cameras), vision and attention, each service watching a spare
    camera key too (``vspare``, ``aspare``) that only the tests publish on; the services'
    logs go to files (``system.logs``)."""
    tmp = tmp_path_factory.mktemp("inputs")
    system = new_system(tmp)
    env = small_models_env(tmp_path_factory)
    system.logs = {name: tmp / f"{name}.log" for name in ("vision", "attention")}
    procs, files = {}, []
    try:
        system.start_router()
        procs["arm-sim"] = tools.spawn("serve", "arm-sim", *system.common(), "--camera-rate",
                                       "2", "--hand-rate", "2", "--state-rate", "0")
        for name, cameras in (("vision", "table,vspare"), ("attention", "hand,aspare")):
            files.append(system.logs[name].open("w"))
            procs[name] = tools.spawn("serve", name, *system.common(), "--cameras", cameras,
                                      env=env, stderr=files[-1])
        for name, process in procs.items():
            system.wait_alive(name, process)
        wait_models_ready(system)
        system.table = Samples(system.session, system.keys.vision_objects("table"))
        system.hand = Samples(system.session, system.keys.attention_fingertips("hand"))
        yield system
    finally:
        for process in reversed(procs.values()):
            tools.stop(process)
        for file in files:
            file.close()
        system.close()


def failed_so_far(stream: Samples) -> int:
    """The failed-frames counter of the newest message of ``stream``."""
    return stream.wait(lambda m: True)["frames"]["failed"]


def put_frame(system, camera_key: str, image: dict) -> None:
    """Publish ``image`` on the camera key with BLOCK: a put's default (DROP) loses a sample
    when a queue is full (the vision burst test saw frames of this size lost on a busy
    machine), and these tests wait for what this one frame does."""
    system.session.put(camera_key, messages.dumps(image),
                       congestion_control=zenoh.CongestionControl.BLOCK)


def put_and_see_it_fail(system, stream: Samples, camera_key: str, image: dict) -> None:
    """Publish ``image`` on the camera key; wait until the service counted it as failed."""
    before = failed_so_far(stream)
    put_frame(system, camera_key, image)
    stream.wait(lambda m: m["frames"]["failed"] > before, timeout=60)


def log_lines(system, service: str, text: str) -> list[str]:
    return [line for line in system.logs[service].read_text().splitlines() if text in line]


# -- 1. the key names the camera -------------------------------------------------------------
@pytest.mark.parametrize("service, spare, fake", [("vision", "vspare", "fake"),
                                                   ("attention", "aspare", "fakehand")])
def test_a_frame_naming_another_camera_than_its_key_is_refused(inputs, service, spare, fake):
    keys = inputs.keys
    if service == "vision":
        results, latest, stream = keys.vision_objects, keys.vision_latest, inputs.table
        image = table_frame(inputs)
    else:
        results, latest, stream = keys.attention_fingertips, keys.attention_latest, inputs.hand
        image = hand_image()
    faked, spared = Samples(inputs.session, results(fake)), Samples(inputs.session, results(spare))
    put_and_see_it_fail(inputs, stream, keys.camera_image(spare), {**image, "camera": fake})
    assert faked.messages == [] and spared.messages == []
    with pytest.raises(NotFoundError):
        query(inputs.session, latest(fake), timeout=30)
    assert len(log_lines(inputs, service, f"names camera {fake!r}")) == 1
    # the same frame naming its key's camera goes through, under that camera
    put_frame(inputs, keys.camera_image(spare), {**image, "camera": spare})
    assert spared.wait(lambda m: True, timeout=60)["camera"] == spare
    assert faked.messages == []
    for latest_stream in (faked, spared):
        latest_stream.close()


def test_the_queries_taking_an_image_keep_the_payloads_camera(inputs):
    image = {**table_frame(inputs), "camera": "elsewhere"}
    assert query(inputs.session, inputs.keys.vision_detect(), image,
                 timeout=30)["camera"] == "elsewhere"
    reply = query(inputs.session, inputs.keys.attention_locate(),
                  {**hand_image(), "camera": "elsewhere"}, timeout=30)
    assert reply["fingertips"]["camera"] == reply["posture"]["camera"] == "elsewhere"


# -- 2. sane intrinsics only -----------------------------------------------------------------
def with_k(image: dict, **entries: float) -> dict:
    """``image`` with entries of its row-major K replaced (``k8=5.0``: K[2][2] = 5)."""
    changed = copy.deepcopy(image)
    for name, value in entries.items():
        changed["intrinsics"]["K"][int(name[1:])] = value
    return changed


BAD_K = {"K[2][2] = 5": {"k8": 5.0}, "negative fx": {"k0": -180.0}, "fx = 1e200": {"k0": 1e200},
         "third row [3, 4, 1]": {"k6": 3.0, "k7": 4.0}, "fy = 0": {"k4": 0.0},
         "fy = 2e6": {"k4": 2e6}, "skew = 1e200": {"k1": 1e200}, "tiny K[2][0]": {"k6": 1e-9},
         "cx far right": {"k2": 1e7}, "cy far above": {"k5": -1e5}, "all zero": {
             f"k{i}": 0.0 for i in range(9)}}


def test_detect_refuses_a_wrong_k_naming_it(inputs):
    image = table_frame(inputs)
    assert len(query(inputs.session, inputs.keys.vision_detect(), image,
                     timeout=30)["objects"]) == 4
    for what, entries in BAD_K.items():
        with pytest.raises(InvalidMessageError) as info:
            query(inputs.session, inputs.keys.vision_detect(), with_k(image, **entries),
                  timeout=30)
        assert info.value.status == 422 and info.value.where.startswith("intrinsics.K"), what


def test_a_streamed_frame_with_a_wrong_k_is_a_failed_frame(inputs):
    spare = Samples(inputs.session, inputs.keys.vision_objects("vspare"))
    image = {**table_frame(inputs), "camera": "vspare"}
    put_and_see_it_fail(inputs, inputs.table, inputs.keys.camera_image("vspare"),
                        with_k(image, k8=5.0))
    assert spare.messages == []
    assert log_lines(inputs, "vision", "intrinsics.K[8]")
    # a K the schema lets through whose rays miss the table (fx, fy 1e-300: the field of
    # view nearly 180 degrees): failed with the reason, not a traceback
    put_and_see_it_fail(inputs, inputs.table, inputs.keys.camera_image("vspare"),
                        with_k(image, k0=1e-300, k4=1e-300))
    assert spare.messages == []
    assert log_lines(inputs, "vision", "does not meet the plane")
    assert "Traceback" not in inputs.logs["vision"].read_text()
    spare.close()


def test_a_streamed_frame_that_is_not_rgb8_is_a_failed_frame_saying_so(inputs):
    spare = Samples(inputs.session, inputs.keys.vision_objects("vspare"))
    image = {**table_frame(inputs), "camera": "vspare", "encoding": "mono8", "step": 160,
             "data": base64.b64encode(bytes(160 * 120)).decode()}
    put_and_see_it_fail(inputs, inputs.table, inputs.keys.camera_image("vspare"), image)
    assert spare.messages == [] and log_lines(inputs, "vision", "needs rgb8 images")
    spare.close()


def mono_image(**intrinsics) -> dict:
    """A 4 x 2 mono8 camera-image message with ``intrinsics``."""
    return {"timestamp": {"sec": 1, "nsec": 0}, "camera": "c", "sequence": 0, "width": 4,
            "height": 2, "encoding": "mono8", "step": 4, "data": "AAAAAAAAAAA=",
            "intrinsics": intrinsics}


def test_the_schema_bounds_k_and_decoding_the_principal_point():
    good = [100.0, 0.0, 2.0, 0, 90.0, 1.0, 0.0, 0, 1]
    assert messages.is_valid("camera-image", mono_image(K=good))
    assert np.array_equal(decode_image(mono_image(K=good)).intrinsics,
                          np.reshape(good, (3, 3)))
    assert messages.is_valid("camera-image", mono_image(K=[1e6, -3.0, 2, 0, 1e-3, 1, 0, 0, 1.0]))
    for i, value in ((0, 0.0), (0, -1.0), (0, 1.1e6), (4, -1.0), (1, 2e6), (3, 0.5),
                     (6, 1e-12), (7, -1.0), (8, 1.0 + 1e-9), (8, 0.0), (2, "1")):
        k = list(good)
        k[i] = value
        assert not messages.is_valid("camera-image", mono_image(K=k)), (i, value)
    # cx in [-width, 2 width], cy in [-height, 2 height]; beyond that (or beyond float
    # range, which a frame's fast parser lets through as an integer) K is refused
    for cx, cy in ((-4.0, -2.0), (8.0, 4.0)):
        decode_image(mono_image(K=[100.0, 0, cx, 0, 100.0, cy, 0, 0, 1]))
    for cx, cy in ((-4.5, 1.0), (8.5, 1.0), (2.0, -2.5), (2.0, 4.5), (10 ** 400, 1.0)):
        image = mono_image(K=[100.0, 0, cx, 0, 100.0, cy, 0, 0, 1])
        with pytest.raises(InvalidMessageError) as info:
            decode_image(image)
        assert info.value.where == "intrinsics.K", (cx, cy)


def test_whole_floats_for_sizes_and_any_quaternion_scale_decode_alike():
    """JSON Schema's integers include 4.0 (the detect route's 500 came from there); only a
    quaternion's direction counts, at 1e300 or 1e-300 as at 1."""
    image = {**mono_image(K=[100.0, 0, 2.0, 0, 100.0, 1.0, 0, 0, 1]),
             "pose": {"position": {"x": 0.0, "y": 0.0, "z": 1.0},
                      "orientation": {"x": 0.7071, "y": 0.7071, "z": 0.0, "w": 0.0}}}
    plain = decode_image(image)
    as_floats = decode_image({**image, "width": 4.0, "height": 2.0, "step": 4.0})
    assert as_floats.pixels.shape == plain.pixels.shape == (2, 4)
    for scale in (1e300, 1e-300):
        q = {"x": scale, "y": scale, "z": 0.0, "w": 0.0}
        scaled = decode_image({**image, "pose": {**image["pose"], "orientation": q}})
        np.testing.assert_allclose(scaled.rotation, plain.rotation, atol=1e-4)


def test_decoding_refuses_stray_characters_extra_bytes_and_a_missing_camera_by_name():
    """What the schema lets through, decoding refuses where it is wrong: base64 with a stray
    character (a lenient decoder skips it), one byte too many, a located image without its
    pose or its intrinsics, a zero quaternion."""
    k = [100.0, 0, 2.0, 0, 100.0, 1.0, 0, 0, 1]
    pose = {"position": {"x": 0.0, "y": 0.0, "z": 1.0},
            "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}
    image = {**mono_image(K=k), "pose": pose}  # 4 x 2 bytes: "AAAAAAAAAAA="
    assert decode_image(image, need_camera=True).pixels.shape == (2, 4)
    for data, what in (("AAAA!AAAAAAA=", "not base64"), ("AAAAAAAAAAAA", "holds 9 bytes")):
        with pytest.raises(InvalidMessageError, match=what) as info:
            decode_image({**image, "data": data})
        assert info.value.where == "data"
    for missing, where in (("pose", "pose"), ("intrinsics", "intrinsics")):
        partial = {k: v for k, v in image.items() if k != missing}
        decode_image(partial)  # fine, unless the camera is needed
        with pytest.raises(InvalidMessageError, match="intrinsics and pose") as info:
            decode_image(partial, need_camera=True)
        assert info.value.where == where
    zero = {**pose, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 0.0}}
    with pytest.raises(InvalidMessageError, match="not all 0") as info:
        decode_image({**image, "pose": zero})
    assert info.value.where == "orientation"


def test_a_frame_is_parsed_with_nan_refused_and_stamped_to_the_nanosecond():
    from sensorimotor_services.sensor_messages import loads_frame, stamp_ns

    assert loads_frame(b'{"a": [1, 2.5]}') == {"a": [1, 2.5]}
    for raw in (b'{"a": NaN}', b'{"a": Infinity}', b"{a"):
        with pytest.raises(InvalidMessageError, match="not valid JSON"):
            loads_frame(raw)
    assert stamp_ns({"sec": 2, "nsec": 5}) == 2_000_000_005


# -- 3. latest ignores the payload -----------------------------------------------------------
PAYLOADS = [None, b"", b"not json", b"NaN", b'{"a": NaN}', b"\xff\xfe", b'{"a": 1}', b"[]"]


@pytest.mark.parametrize("service", ["vision", "attention"])
def test_latest_ignores_any_payload(inputs, service):
    keys = inputs.keys
    key = keys.vision_latest("table") if service == "vision" else keys.attention_latest("hand")
    missing = (keys.vision_latest("attic") if service == "vision"
               else keys.attention_latest("attic"))
    for payload in PAYLOADS:
        reply = query(inputs.session, key, payload=payload, timeout=30)
        messages.validate("vision-objects" if service == "vision"
                          else "attention-locate-reply", reply)
        with pytest.raises(ServiceError) as info:
            query(inputs.session, missing, payload=payload, timeout=30)
        assert info.value.status == 404, (payload, json.dumps(info.value.to_body()))


def test_latest_of_a_camera_not_watched_says_which_are(inputs):
    for key, service in ((inputs.keys.vision_latest("nope"), "vision"),
                         (inputs.keys.attention_latest("table"), "attention")):
        with pytest.raises(NotFoundError, match=f"{service} watches no camera named") as info:
            query(inputs.session, key, timeout=30)
        assert "it watches: " in str(info.value)
