"""The arm simulator service against real processes: arms, fk, move, joint commands and their
refusals, state, camera and hand streams, ground truth; its gateway routes."""

from __future__ import annotations

import json
import threading
import time
from collections import defaultdict

import httpx
import numpy as np
import pytest

from sensorimotor.kinematics import puma, redundant_arm
from sensorimotor.service import messages
from sensorimotor.service.client import query
from sensorimotor.service.errors import InvalidMessageError, NotFoundError
from sensorimotor.sim.arms import default_arms
from sensorimotor_services.gateway.sensor_models import (
    ArmInfo,
    ArmList,
    ArmState,
    FkReply,
    MoveReply,
)
from sensorimotor_services.sensor_messages import decode_image, stamp_ns, vec
from tests.services.conftest import wait_until

PUMA, REDUNDANT = default_arms()
HOME = [float(v) for v in puma.HOME]


class Streams:
    """Every sample under the namespace, by key, with a condition to wait on."""

    def __init__(self, session, namespace: str) -> None:
        self.samples: dict[str, list[dict]] = defaultdict(list)
        self.cond = threading.Condition()
        self.sub = session.declare_subscriber(f"{namespace}/**", self._on)

    def _on(self, sample) -> None:
        raw = sample.payload.to_bytes()
        try:
            doc = json.loads(raw)
        except ValueError:
            doc = {"raw": raw.decode("utf-8", "replace")}
        with self.cond:
            self.samples[str(sample.key_expr)].append(doc)
            self.cond.notify_all()

    def mark(self, key: str) -> int:
        with self.cond:
            return len(self.samples[key])

    def wait(self, key: str, predicate, timeout: float = 20.0, since: int | None = None
             ) -> dict:
        """The first sample on ``key`` since ``since`` (default: now) satisfying ``predicate``."""
        with self.cond:
            start = len(self.samples[key]) if since is None else since
            found: list[dict] = []

            def ready() -> bool:
                found[:] = [d for d in self.samples[key][start:] if predicate(d)]
                return bool(found)
            assert self.cond.wait_for(ready, timeout), f"nothing on {key} within {timeout} s"
            return found[0]


@pytest.fixture(scope="module")
def sim(new_system, tools, tmp_path_factory):
    system = new_system(tmp_path_factory.mktemp("armsim"))
    process = None
    try:
        system.start_router()
        process = tools.spawn("serve", "arm-sim", *system.common(), "--camera-rate", "5",
                              "--hand-rate", "5", "--state-rate", "20")
        system.wait_alive("arm-sim", process)
        system.arm_sim = process
        system.start_gateway()
        system.streams = Streams(system.session, system.namespace)
        yield system
    finally:
        if process is not None:
            tools.stop(process)
        system.close()


def ask(sim, key: str, body=None, timeout: float = 30.0):
    return query(sim.session, key, body, timeout=timeout)


def test_arms_are_described_and_schema_valid(sim):
    arms = ask(sim, sim.keys.arms())
    messages.validate("arm-list", arms)
    by_name = {a["arm"]: a for a in arms["arms"]}
    assert set(by_name) == {"puma", "redundant"}
    assert by_name["puma"]["n_joints"] == 6 and by_name["redundant"]["n_joints"] == 4
    assert by_name["puma"]["model"] == "puma-position"
    assert by_name["redundant"]["scale"] == pytest.approx(0.25)
    assert np.allclose(np.array(by_name["puma"]["limits"]), puma.JOINT_LIMITS)
    assert ask(sim, sim.keys.arm_op("redundant", "info")) == by_name["redundant"]


def test_fk_is_the_kinematics_in_the_world_frame(sim):
    q = [0.2, 0.9, -2.9, 0.1, 0.5, 0.0]
    reply = ask(sim, sim.keys.arm_op("puma", "fk"), {"joints": q})
    assert np.allclose(vec(reply["tool"]["position"]), PUMA.to_world(puma.position(q))[0],
                       atol=1e-6)
    q = [1.4, 0.7, -0.6, -0.6]
    reply = ask(sim, sim.keys.arm_op("redundant", "fk"), {"joints": q})
    assert np.allclose(vec(reply["tool"]["position"]),
                       REDUNDANT.to_world(redundant_arm.fk(q))[0], atol=1e-6)


def test_move_settles_at_bounded_speed_and_reports_the_pose(sim):
    start = ask(sim, sim.keys.arm_op("puma", "current"))
    distance = np.abs(np.array(HOME) - start["joints"]).max()
    assert distance > 0.3, start  # the arm starts parked: a move long enough to be timed
    reply = ask(sim, sim.keys.arm_op("puma", "move"), {"joints": HOME, "speed": 1.5})
    messages.validate("arm-move-reply", reply)
    assert reply["outcome"] == "settled" and np.allclose(reply["joints"], HOME)
    fk = ask(sim, sim.keys.arm_op("puma", "fk"), {"joints": HOME})
    assert reply["tool"] == fk["tool"]
    assert reply["duration_ms"] >= 0.9 * distance / 1.5 * 1e3  # no faster than allowed
    states = [s for s in sim.streams.samples[sim.keys.arm_state("puma")]
              if stamp_ns(s["timestamp"]) / 1e9 >= time.time() - reply["duration_ms"] / 1e3]
    assert len(states) >= 5, len(states)  # 20 states/s over the move: steps to check
    for a, b in zip(states, states[1:], strict=False):
        dt = b["sim_time"] - a["sim_time"]
        assert np.abs(np.subtract(b["joints"], a["joints"])).max() <= 1.5 * dt + 1e-9
    now = ask(sim, sim.keys.arm_op("puma", "current"))
    assert not now["moving"] and now["command"] == reply["command"]


def test_joint_commands_move_the_arm_and_bad_ones_are_refused(sim):
    key, state_key = sim.keys.arm_joint_command("redundant"), sim.keys.arm_state("redundant")
    rejected = sim.keys.arm_joint_rejected("redundant")
    target = [1.2, 0.8, -0.7, -0.5]
    mark = sim.streams.mark(state_key)
    sim.session.put(key, json.dumps({"joints": target, "speed": 2.0}))
    settled = sim.streams.wait(state_key, lambda s: np.allclose(s["joints"], target)
                               and not s["moving"], since=mark)
    before = settled["command"]
    bad = {"nan": b'{"joints": [1.2, NaN, -0.7, -0.5], "id": "nan"}',
           "limits": json.dumps({"joints": [1.2, 0.8, -0.7, 0.5], "id": "limits"}).encode(),
           "length": json.dumps({"joints": [1.2, 0.8], "id": "length"}).encode(),
           "speed": json.dumps({"joints": target, "speed": 50.0, "id": "speed"}).encode(),
           "json": b"{joints"}
    wheres = {"nan": "joints[1]", "limits": "joints[3]", "length": "joints", "speed": "speed"}
    for name, payload in bad.items():
        mark = sim.streams.mark(rejected)
        sim.session.put(key, payload)
        refusal = sim.streams.wait(rejected, lambda r, n=name: r.get("id") == n
                                   or (n == "json" and r.get("id") is None), since=mark)
        messages.validate("arm-joint-rejection", refusal)
        assert refusal["error"]["error"]["status"] == 422
        if name in wheres:
            assert refusal["error"]["error"]["where"] == wheres[name], refusal
    now = ask(sim, sim.keys.arm_op("redundant", "current"))
    assert now["command"] == before and np.allclose(now["target"], target)  # nothing moved


def test_move_errors_are_typed_and_a_newer_command_preempts(sim):
    with pytest.raises(InvalidMessageError) as info:
        ask(sim, sim.keys.arm_op("puma", "move"), {"joints": [0, 0.7, -5.0, 0, 0.7, 0]})
    assert info.value.code == "invalid_joints" and info.value.where == "joints[2]"
    assert "outside the limits" in info.value.message
    with pytest.raises(InvalidMessageError):
        ask(sim, sim.keys.arm_op("puma", "fk"), {"joints": [0, "x", 0, 0, 0, 0]})
    with pytest.raises(NotFoundError) as info:
        ask(sim, sim.keys.arm_op("scara", "move"), {"joints": [0.0]})
    assert info.value.code == "unknown_arm"
    outcome = {}

    def slow_move():
        outcome["reply"] = ask(sim, sim.keys.arm_op("puma", "move"),
                               {"joints": [0.5, *HOME[1:]], "speed": 0.2})

    thread = threading.Thread(target=slow_move)
    thread.start()
    sim.streams.wait(sim.keys.arm_state("puma"), lambda s: s["moving"])
    sim.session.put(sim.keys.arm_joint_command("puma"), json.dumps({"joints": HOME}))
    thread.join(30)
    assert outcome["reply"]["outcome"] == "preempted"
    assert np.allclose(outcome["reply"]["target"], [0.5, *HOME[1:]])  # its own target
    assert np.allclose(ask(sim, sim.keys.arm_op("puma", "current"))["target"], HOME)


def test_camera_images_carry_intrinsics_and_pose_that_locate_the_toys(sim):
    ask(sim, sim.keys.arm_op("puma", "move"), {"joints": list(PUMA.park)})
    ask(sim, sim.keys.arm_op("redundant", "move"), {"joints": list(REDUNDANT.park)})
    truth = ask(sim, sim.keys.scene_objects())
    messages.validate("scene-objects", truth)
    assert len(truth["objects"]) == 4 and truth["table"]["height"] == pytest.approx(0.625)
    after = time.time_ns()
    message = sim.streams.wait(sim.keys.camera_image("table"),
                               lambda m: stamp_ns(m["timestamp"]) > after)
    messages.validate("camera-image", message)
    image = decode_image(message, need_camera=True)
    assert image.pixels.shape == (120, 160, 3) and message["encoding"] == "rgb8"
    for obj in truth["objects"]:  # each toy projects near its centre (the torus has a hole)
        cam = image.rotation.T @ (vec(obj["position"]) + [0, 0, 0.01] - image.position)
        u, v, w = image.intrinsics @ cam
        col, row = int(round(u / w)), int(round(v / w))
        assert image.pixels[row - 6:row + 7, col - 6:col + 7].max() > 60, (obj["class"], row,
                                                                           col)
    assert image.pixels[2, 2].max() < 40  # the dark table, no arm in view
    hand = sim.streams.wait(sim.keys.camera_image("hand"), lambda m: True)
    assert hand["encoding"] == "mono8" and (hand["width"], hand["height"]) == (80, 80)
    truth_hand = sim.streams.wait(sim.keys.scene_hand(),
                                  lambda t: t["sequence"] > hand["sequence"])
    messages.validate("hand-truth", truth_hand)
    assert [t["finger"] for t in truth_hand["fingertips"]][:2] == ["thumb", "index"]


def test_http_routes_follow_the_completion_error_rules(sim):
    """(The answers are the simulator's, passed through: each must also be what the route's
    response model, the one /openapi.json documents, accepts.)"""
    with httpx.Client(base_url=sim.url, timeout=30.0) as http:
        r = http.get("/v1/arms")
        assert r.status_code == 200 and len(ArmList.model_validate(r.json()).arms) == 2
        assert ArmInfo.model_validate(http.get("/v1/arms/puma").json()).n_joints == 6
        state = ArmState.model_validate(http.get("/v1/arms/redundant/state").json())
        assert state.arm == "redundant"
        r = http.get("/v1/arms/scara")
        assert r.status_code == 404 and r.json()["error"]["code"] == "unknown_arm"
        assert http.get("/v1/arms/no%20such").status_code == 404
        r = http.post("/v1/arms/puma/fk", json={"joints": HOME})
        assert r.status_code == 200 and len(FkReply.model_validate(r.json()).joints) == 6
        for body, where in (({"joints": [0.0, True, 0, 0, 0, 0]}, "joints[1]"),
                            ({"joints": HOME, "extra": 1}, "extra"),
                            ({"joints": HOME[:3]}, "joints")):
            r = http.post("/v1/arms/puma/fk", json=body)
            assert r.status_code == 422 and r.json()["error"]["where"] == where, r.text
        r = http.post("/v1/arms/puma/move", content=b'{"joints": [0, NaN, 0, 0, 0, 0]}',
                      headers={"content-type": "application/json"})
        assert r.status_code == 422
        r = http.post("/v1/arms/puma/move", json={"joints": HOME, "speed": 2.0})
        assert r.status_code == 200 and MoveReply.model_validate(r.json()).outcome == "settled"


def test_the_hand_truth_is_that_of_the_image_with_its_sequence(sim):
    # Both streams drop rather than block (CongestionControl.DROP), so the truth of one
    # given image may be lost on the way: take a truth whose image arrived too, whichever.
    images, truths = sim.keys.camera_image("hand"), sim.keys.scene_hand()
    mark = sim.streams.mark(truths)

    def image_of(truth: dict) -> dict | None:  # the hand image of the same sequence
        return next((m for m in sim.streams.samples[images]
                     if m["sequence"] == truth["sequence"]), None)
    truth = sim.streams.wait(truths, lambda t: image_of(t) is not None, since=mark)
    assert truth["timestamp"] == image_of(truth)["timestamp"]  # the same capture
    assert truth["camera"] == "hand"


def test_a_move_that_cannot_settle_within_its_timeout_says_so(sim):
    move = sim.keys.arm_op("redundant", "move")
    park = list(REDUNDANT.park)
    ask(sim, move, {"joints": park, "speed": 2.0})
    far = [park[0] + 1.0, *park[1:]]
    reply = ask(sim, move, {"joints": far, "speed": 0.2, "timeout_s": 0.3})  # 5 s to go
    assert reply["outcome"] == "timeout" and reply["target"] == pytest.approx(far)
    assert ask(sim, move, {"joints": park, "speed": 2.0})["outcome"] == "settled"


def test_gateway_answers_503_at_once_without_the_simulator(sim, tools):
    # runs last in this module: it stops the simulator
    assert tools.stop(sim.arm_sim) == 0
    sim.wait_alive("arm-sim", sim.arm_sim, alive=False)
    with httpx.Client(base_url=sim.url, timeout=30.0) as http:
        # the gateway learns of the token's end on its own session: only its answers tell
        wait_until(lambda: "arm-sim" not in http.get("/healthz").json()["services"], 30,
                   "the gateway saw the simulator's token go", interval=0.02)
        for method, path, body in (("GET", "/v1/arms", None), ("GET", "/v1/arms/puma", None),
                                   ("POST", "/v1/arms/puma/move", {"joints": HOME})):
            started = time.monotonic()
            r = http.request(method, path, json=body)
            elapsed = time.monotonic() - started
            # at once: refused on the missing liveliness token, not after asking
            assert r.status_code == 503, r.text
            message = r.json()["error"]["message"]
            assert "arm-sim" in message and "no liveliness token" in message, message
            assert elapsed < 5.0, f"{method} {path}: 503 after {elapsed:.2f} s"  # no hang
