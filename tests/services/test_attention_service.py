"""The attention service against real processes: fingertips of the hand camera near the truth,
the posture from the PSOM server's hand-posture model (or, without it, fingertips and the
reason), locate and latest, its HTTP routes."""

from __future__ import annotations

import threading
import time

import httpx
import numpy as np
import pytest
from samples import Samples  # tests/services/
from trained_models import small_models_env

from sensorimotor.hand import HandRenderer
from sensorimotor.service import messages
from sensorimotor.service.client import query
from sensorimotor.service.errors import InvalidMessageError
from sensorimotor_services.attention.service import posture_query
from sensorimotor_services.gateway.sensor_models import LocateReply
from sensorimotor_services.sensor_messages import image_message


@pytest.fixture(scope="module")
def att(new_system, tools, tmp_path_factory):
    system = new_system(tmp_path_factory.mktemp("attention"))
    env = small_models_env(tmp_path_factory)
    procs = []
    try:
        system.start_router()
        system.start_psom()
        system.truth = Samples(system.session, system.keys.scene_hand())
        system.tips = Samples(system.session, system.keys.attention_fingertips("hand"))
        system.postures = Samples(system.session, system.keys.attention_posture("hand"))
        procs.append(tools.spawn("serve", "arm-sim", *system.common(), "--camera-rate", "0",
                                 "--hand-rate", "8", "--state-rate", "0"))
        procs.append(tools.spawn("serve", "attention", *system.common(), env=env))
        system.wait_alive("arm-sim", procs[0])
        system.wait_alive("attention", procs[1])
        system.start_gateway()
        system.env_attention = env
        yield system
    finally:
        for process in reversed(procs):
            tools.stop(process)
        system.close()


def test_fingertips_follow_the_hand_and_the_posture_comes_from_the_psom(att):
    tips = att.tips.wait_count(12)
    truth = {t["sequence"]: t for t in att.truth.wait_count(12)}
    errors = []
    for message in tips:
        messages.validate("fingertips", message)
        t = truth.get(message["sequence"])
        if t is None:
            continue
        for found, true in zip(message["fingertips"], t["fingertips"], strict=True):
            assert found["finger"] == true["finger"]
            if true["visible"]:
                errors.append(np.hypot(found["u"] - true["u"], found["v"] - true["v"]))
    assert len(errors) >= 20 and np.median(errors) < 3.0, np.round(errors, 1)
    postures = att.postures.wait_count(12)
    for p in postures:
        messages.validate("hand-posture", p)
    good = [p for p in postures if p["posture"] is not None]
    assert good, postures[-1]
    assert set(good[-1]["posture"]) == {"open", "fist", "grip", "roll", "pitch"}
    frames = tips[-1]["frames"]
    assert frames["processed"] >= 12 and frames["received"] >= frames["processed"]


def hand_image(sequence: int = 0, params=(0.6, 0.2, 0.3, 0.1, -0.1)) -> dict:
    with HandRenderer() as renderer:
        image, _, _ = renderer.render(np.asarray(params))
    return image_message(image, "hand", sequence, time.time_ns())


def test_locate_and_latest(att):
    reply = query(att.session, att.keys.attention_locate(), hand_image(), timeout=30)
    messages.validate("attention-locate-reply", reply)
    assert len(reply["fingertips"]["fingertips"]) == 5
    assert reply["posture"]["posture"]["open"] == pytest.approx(0.6, abs=0.35)
    latest = query(att.session, att.keys.attention_latest("hand"), timeout=30)
    assert latest["fingertips"]["camera"] == "hand"
    wrong = image_message(np.zeros((40, 40), np.uint8), "hand", 0, time.time_ns())
    with pytest.raises(InvalidMessageError, match="80 x 80"):
        query(att.session, att.keys.attention_locate(), wrong, timeout=30)
    rgb = image_message(np.zeros((80, 80, 3), np.uint8), "hand", 0, time.time_ns())
    with pytest.raises(InvalidMessageError, match="mono8"):
        query(att.session, att.keys.attention_locate(), rgb, timeout=30)


def test_an_image_without_a_hand_is_refused_not_given_guessed_fingertips(att):
    """A blank frame got five "fingertips" and a posture (only the residual, ~100 against 2-3
    for a hand, gave it away)."""
    noise = np.random.default_rng(3).integers(0, 256, (80, 80), dtype=np.uint8)
    for pixels in (np.zeros((80, 80), np.uint8), np.full((80, 80), 200, np.uint8), noise):
        image = image_message(pixels, "hand", 0, time.time_ns())
        with pytest.raises(InvalidMessageError, match="no hand in the image") as refused:
            query(att.session, att.keys.attention_locate(), image, timeout=30)
        assert refused.value.code == "no_hand"
    with httpx.Client(base_url=att.url, timeout=30.0) as http:
        r = http.post("/v1/attention/locate",
                      json=image_message(np.zeros((80, 80), np.uint8), "hand", 0, 1))
        assert r.status_code == 422 and r.json()["error"]["code"] == "no_hand"


def test_http_routes(att):
    with httpx.Client(base_url=att.url, timeout=30.0) as http:
        r = http.get("/v1/attention/hand/latest")  # passed through: the response model holds
        assert r.status_code == 200
        assert len(LocateReply.model_validate(r.json()).fingertips.fingertips) == 5
        assert http.get("/v1/attention/eye/latest").status_code == 404
        r = http.post("/v1/attention/locate", json=hand_image())
        assert r.status_code == 200
        assert LocateReply.model_validate(r.json()).posture.model == "hand-posture"
        r = http.post("/v1/attention/locate", json={**hand_image(), "sequence": -1})
        assert r.status_code == 422


def test_without_the_posture_model_fingertips_still_come_with_the_reason(att, tools):
    namespace = att.namespace + "-bare"  # same router, no PSOM server in this namespace
    process = tools.spawn("serve", "attention", "--connect", att.endpoint, "--namespace",
                          namespace, "--log-level", "WARNING", env=att.env_attention)
    try:
        from sensorimotor.service.client import AliveServices
        from sensorimotor.service.keys import Keys

        keys = Keys(namespace)
        with AliveServices(att.session, keys) as alive:
            assert alive.wait_for(["attention"], 60)
        tips = Samples(att.session, keys.attention_fingertips("hand"))
        postures = Samples(att.session, keys.attention_posture("hand"))
        image = hand_image()
        for sequence in range(3):  # the first frame starts the (cached) cascade's loading
            att.session.put(keys.camera_image("hand"), messages.dumps(
                {**image, "sequence": sequence}))
        streamed = postures.wait_count(1, timeout=60)[0]
        assert streamed["posture"] is None and "fingertips only" in streamed["reason"]
        assert len(tips.wait_count(1)[0]["fingertips"]) == 5
        reply = query(att.session, keys.attention_locate(), image, timeout=30)
        LocateReply.model_validate(reply)  # what the gateway would pass through, posture null
        assert len(reply["fingertips"]["fingertips"]) == 5
        assert reply["posture"]["posture"] is None
        assert "fingertips only" in reply["posture"]["reason"]
    finally:
        assert tools.stop(process) == 0


def test_posture_query_uses_the_models_fingertip_dimensions():
    tips = np.arange(10, dtype=float).reshape(5, 2)
    dims = ["open", "fist", "grip", "roll", "pitch", "thumb_u", "thumb_v", "little_u",
            "little_v"]
    assert posture_query(dims, tips) == {"given": {"thumb_u": 0.0, "thumb_v": 1.0,
                                                   "little_u": 8.0, "little_v": 9.0}}
    with pytest.raises(InvalidMessageError):
        posture_query(["a", "b"], tips)


def test_a_caller_during_the_posture_model_look_up_waits_for_its_answer(monkeypatch):
    """Frames and locate queries run on several threads; the second caller used to get
    "posture": null with an empty reason while the first one was still asking."""
    import sensorimotor_services.attention.service as attention
    from sensorimotor.hand import FINGERS
    from sensorimotor.service.config import ZenohSettings

    dims = [f"{f}_{c}" for f in FINGERS for c in "uv"] + ["open", "fist", "grip", "roll",
                                                          "pitch"]
    asked, answer = threading.Event(), threading.Event()

    def psom(session, key, body=None, timeout=10.0, **kw):
        if key.endswith("/info"):
            asked.set()
            assert answer.wait(10)
            return {"dims": dims}
        return {"values": {n: 0.1 for n in dims}, "residual": 0.0}

    monkeypatch.setattr(attention, "query", psom)
    service = attention.AttentionService(ZenohSettings(connect=()))
    monkeypatch.setattr(type(service), "session", property(lambda self: None))
    tips = np.full((5, 2), 40.0)
    out = {}
    first = threading.Thread(target=lambda: out.setdefault(1, service._posture(tips)))
    second = threading.Thread(target=lambda: out.setdefault(2, service._posture(tips)))
    first.start()
    assert asked.wait(10)
    second.start()
    second.join(0.5)  # it must wait for the look-up, not answer without it
    answer.set()
    first.join(10)
    second.join(10)
    assert out[1]["posture"] is not None and out[2]["posture"] is not None


def test_the_posture_model_is_looked_up_again_only_after_a_while_saying_why_not(monkeypatch):
    """Without the model every frame still gets its posture message, with the reason; the
    PSOM server is asked again every MODEL_RETRY_S s, not at every frame; a model deleted
    while in use is looked up again later."""
    import sensorimotor_services.attention.service as attention
    from sensorimotor.hand import FINGERS
    from sensorimotor.service.config import ZenohSettings
    from sensorimotor.service.errors import NotFoundError, ServiceTimeoutError

    dims = [f"{f}_{c}" for f in FINGERS for c in "uv"] + ["open", "fist", "grip", "roll",
                                                          "pitch"]
    asked: list[str] = []
    answers = {"info": NotFoundError("no such model"), "complete": None}

    def psom(session, key, body=None, timeout=10.0, **kw):
        what = key.rsplit("/", 1)[-1]
        asked.append(what)
        answer = answers[what]
        if isinstance(answer, Exception):
            raise answer
        return answer

    monkeypatch.setattr(attention, "query", psom)
    service = attention.AttentionService(ZenohSettings(connect=()))
    monkeypatch.setattr(type(service), "session", property(lambda self: None))
    tips = np.full((5, 2), 40.0)

    def later() -> None:  # as if MODEL_RETRY_S had passed since the last look-up
        service._dims_checked -= attention.MODEL_RETRY_S

    first = service._posture(tips)
    assert (first["posture"], first["residual"]) == (None, None)
    assert first["reason"] == ("the PSOM server does not serve 'hand-posture' (not_found); "
                               "fingertips only")
    assert service._posture(tips) == first and asked == ["info"]  # not asked again yet
    later()
    answers["info"] = ServiceTimeoutError("no answer")
    assert service._posture(tips)["reason"] == ("the PSOM server did not answer (timeout); "
                                                "fingertips only")
    later()
    answers["info"] = {"dims": dims}
    answers["complete"] = {"values": {n: 0.25 for n in dims}, "residual": 0.5}
    served = service._posture(tips)
    assert served["posture"] == {n: 0.25 for n in ("open", "fist", "grip", "roll", "pitch")}
    assert served["residual"] == 0.5 and "reason" not in served
    assert asked == ["info", "info", "info", "complete"]
    answers["complete"] = NotFoundError("model 'hand-posture' was deleted")
    gone = service._posture(tips)
    assert gone["posture"] is None and gone["reason"] == ("not_found: model 'hand-posture' "
                                                          "was deleted")
    again = service._posture(tips)  # the model is looked up again later, not asked now
    assert again["reason"] == first["reason"]  # the same words as before the model came
    assert asked == ["info", "info", "info", "complete", "complete"]


def test_a_locate_query_starts_the_cascade_as_a_frame_does(monkeypatch):
    """The cascade is made on the first frame or locate query: a system that only queries
    must not wait for a frame that never comes."""
    import sensorimotor_services.attention.service as attention
    from sensorimotor.service.base import Request
    from sensorimotor.service.config import ZenohSettings
    from sensorimotor.service.errors import NotReadyError

    service = attention.AttentionService(ZenohSettings(connect=()))
    started = []
    monkeypatch.setattr(service.model, "start", lambda on_ready=None: started.append(on_ready))
    request = Request(service.keys.attention_locate(), "", hand_image(), 0)
    with pytest.raises(NotReadyError):  # (the patched start trains nothing)
        service.locate(request)
    assert len(started) == 1


def test_the_cascades_cache_key_is_what_shapes_it_and_a_hand_camera_is_needed():
    import pydantic

    from sensorimotor_services.attention.settings import AttentionSettings

    base = AttentionSettings().recipe()
    for change in ({"train_images": 50}, {"augment_to": 0}, {"seed": 1}):
        assert AttentionSettings(**change).recipe() != base, change
    for change in ({"cameras": "left,right"}, {"posture_model": "other"},
                   {"posture_timeout_s": 1.0}):
        assert AttentionSettings(**change).recipe() == base, change
    for cameras in ("", " , "):
        with pytest.raises(pydantic.ValidationError, match="at least one hand camera"):
            AttentionSettings(cameras=cameras)


@pytest.mark.filterwarnings("ignore:Number of distinct clusters")  # 10 hands, no augmentation
def test_a_saved_cascade_loads_with_its_whole_configuration(tmp_path):
    """The loader once rebuilt the configuration field by field and dropped the refinement;
    now every field comes back, the 40 x 40 stage's HOG included, and so do the estimates."""
    from dataclasses import replace

    from sensorimotor.hand import render_dataset
    from sensorimotor_services.attention import training
    from sensorimotor_services.attention.settings import AttentionSettings

    cascade = training.train(AttentionSettings(train_images=10, augment_to=0))
    cascade.config = replace(cascade.config, refine_iterations=2, refine_tolerance=0.25)
    training.save(cascade, tmp_path)
    loaded = training.load(tmp_path)
    assert loaded.config == cascade.config and loaded.config.stages[1].hog is not None
    images = render_dataset(4, 77, placement=False, progress=False).images
    np.testing.assert_allclose(loaded.predict(images), cascade.predict(images))
