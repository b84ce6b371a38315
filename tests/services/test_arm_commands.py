"""Joint commands of the arm simulator over Zenoh: parsed strictly, refused where the fault is
with the caller's id, for any arm chunk; bursts (the newest command wins); a state stream
without gaps whatever queries come; read-only queryables that ignore their payload."""

from __future__ import annotations

import json
import time
from concurrent.futures import ThreadPoolExecutor
from types import SimpleNamespace

import numpy as np
import pytest
import test_arm_sim  # tests/services/: the simulator fixture and its helpers
import zenoh

from sensorimotor.service import messages
from sensorimotor.service.client import query
from sensorimotor.service.config import ZenohSettings
from sensorimotor.service.errors import NotFoundError
from sensorimotor_services.arm_sim.commands import CommandQueue
from sensorimotor_services.arm_sim.service import COMMANDS_WAITING, ArmSimulator

sim = test_arm_sim.sim  # a router, the simulator and a gateway for this module
ask = test_arm_sim.ask


def refusal_of(sim, arm: str, payload: bytes | str, timeout: float = 10.0) -> dict:
    """Put ``payload`` on ``arm``'s command key; the refusal published for it."""
    rejected = sim.keys.arm_joint_rejected(arm)
    mark = sim.streams.mark(rejected)
    sim.session.put(sim.keys.arm_joint_command(arm), payload)
    refusal = sim.streams.wait(rejected, lambda r: True, timeout=timeout, since=mark)
    messages.validate("arm-joint-rejection", refusal)
    return refusal


def test_a_huge_integer_is_refused_at_its_joint_with_the_id(sim):
    payload = '{"joints":[' + "9" * 400 + ',0,0,0,0,0],"id":"c9"}'
    refusal = refusal_of(sim, "puma", payload)
    error = refusal["error"]["error"]
    assert (error["code"], error["status"], error["where"]) == ("invalid_joints", 422,
                                                                "joints[0]"), refusal
    assert "joints[0]" in error["message"] and "float" in error["message"]
    assert refusal["id"] == "c9" and refusal["command"]["joints"][1:] == [0] * 5


def test_bytes_that_are_not_utf8_json_are_refused_as_such(sim):
    error = refusal_of(sim, "puma", b"\x00\x01garbage")["error"]["error"]
    assert error["status"] == 422 and "JSON" in error["message"], error
    assert "utf-16" not in error["message"]


@pytest.mark.parametrize("token", ["NaN", "Infinity", "-Infinity"])
def test_a_speed_that_is_not_finite_is_refused_by_name(sim, token):
    payload = '{"joints":[1.2,0.8,-0.7,-0.5],"speed":' + token + ',"id":"s"}'
    refusal = refusal_of(sim, "redundant", payload)
    error = refusal["error"]["error"]
    assert (error["code"], error["status"], error["where"]) == ("invalid_joints", 422,
                                                                "speed"), refusal
    assert error["message"].startswith(f"speed is {token}") and "finite" in error["message"]
    assert "null" not in error["message"] and refusal["id"] == "s"


@pytest.mark.parametrize("arm", ["nope", "_x", "ärm", "a b", "x" * 300])
def test_a_command_to_any_unknown_arm_chunk_is_refused_with_404(sim, arm):
    refusal = refusal_of(sim, arm, json.dumps({"joints": [0.0], "id": "who"}))
    error = refusal["error"]["error"]
    assert (error["code"], error["status"]) == ("unknown_arm", 404), refusal
    assert refusal["arm"] == arm[:256] and refusal["id"] == "who"


def test_after_a_burst_the_arm_heads_for_the_last_command(sim):
    info = ask(sim, sim.keys.arm_op("redundant", "info"))
    low, high = np.array(info["limits"]).T
    park = np.clip(info["park"], low, high)
    first = np.linspace(low[0] + 0.1, high[0] - 0.1, 1001)
    payloads = [json.dumps({"joints": [round(float(q), 6), *park[1:].tolist()], "id": f"b{i}"})
                for i, q in enumerate(first)]
    last = json.loads(payloads[-1])["joints"]
    rejected, state = sim.keys.arm_joint_rejected("redundant"), sim.keys.arm_state("redundant")
    mark, state_mark = sim.streams.mark(rejected), sim.streams.mark(state)
    publisher = sim.session.declare_publisher(sim.keys.arm_joint_command("redundant"),
                                              congestion_control=zenoh.CongestionControl.BLOCK)
    try:
        for payload in payloads:  # as fast as the loop goes (~10-20 ms)
            publisher.put(payload)
    finally:
        publisher.undeclare()
    # the state stream (20/s) carries the target: the arm heads for the last command's
    sim.streams.wait(state, lambda s: np.allclose(s["target"], last), since=state_mark)
    assert np.allclose(ask(sim, sim.keys.arm_op("redundant", "current"))["target"], last)
    assert only_refusal_since(sim, "redundant", mark) == "marker"  # none for the burst


def only_refusal_since(sim, arm: str, mark: int) -> str:
    """Send a command that is refused (its id ``marker``) and wait for its refusal: refusals
    come in order, so any other since ``mark`` came first. The ids of all of them."""
    rejected = sim.keys.arm_joint_rejected(arm)
    sim.session.put(sim.keys.arm_joint_command(arm), b'{"joints": [], "id": "marker"}')
    sim.streams.wait(rejected, lambda r: r["id"] == "marker", since=mark)
    return ",".join(str(r["id"]) for r in sim.streams.samples[rejected][mark:])


def test_a_command_on_a_wildcard_key_is_refused_without_a_broadcast_refusal(sim):
    """A put on arm/*/joints/cmd reaches the simulator; its refusal would reach every arm's
    refusal subscribers, so it is only logged."""
    rejected, wild = sim.keys.arm_joint_rejected("puma"), sim.keys.arm_joint_rejected("*")
    mark, wild_mark = sim.streams.mark(rejected), sim.streams.mark(wild)
    sim.session.put(sim.keys.arm_joint_command("*"), b'{"joints": [0], "id": "wild"}')
    assert only_refusal_since(sim, "puma", mark) == "marker"  # the wildcard one would come first
    assert sim.streams.samples[wild][wild_mark:] == []  # (samples are kept by their own key)


def test_a_lone_surrogate_is_refused_and_the_refusal_still_published(sim):
    refusal = refusal_of(sim, "puma", b'{"joints": [0, 0, 0, 0, 0, 0], "id": "\\ud800"}')
    assert "lone surrogate" in refusal["error"]["error"]["message"]
    assert refusal["id"] is None and isinstance(refusal["command"], str)


def test_a_full_queue_drops_the_oldest_command_of_the_same_arm_only():
    commands = CommandQueue(3)
    assert commands.put("a", b"1") and commands.put("b", b"1") and commands.put("a", b"2")
    assert commands.put("a", b"3")  # supersedes a/1, which is dropped
    assert not commands.put("c", b"1")  # it would drop b's latest command: refused
    assert [commands.get(0) for _ in range(3)] == [("b", b"1"), ("a", b"2"), ("a", b"3")]
    assert commands.get(0) is None and commands.dropped == 1


def test_a_command_no_older_one_makes_room_for_is_refused_as_overloaded_with_its_id():
    """(In process, with a fake session: the command thread does not run, so the queue stays
    full.)"""
    simulator = ArmSimulator(ZenohSettings(namespace="t"))
    puts = []
    simulator._session = SimpleNamespace(put=lambda key, payload, **_: puts.append(
        (key, json.loads(payload))))

    def command(arm: str, body: dict) -> None:
        payload = json.dumps(body).encode()
        simulator._on_command(SimpleNamespace(
            key_expr=f"t/arm/{arm}/joints/cmd",
            payload=SimpleNamespace(to_bytes=lambda: payload)))

    for i in range(COMMANDS_WAITING + 5):  # the newest win: no refusal
        command("puma", {"joints": [0.0] * 6, "id": f"p{i}"})
    assert puts == [] and simulator._commands.dropped == 5
    command("redundant", {"joints": [0.0] * 4, "id": "r1"})
    [(key, refusal)] = puts
    messages.validate("arm-joint-rejection", refusal)
    assert key == "t/arm/redundant/joints/rejected" and refusal["id"] == "r1"
    error = refusal["error"]["error"]
    assert (error["code"], error["status"]) == ("overloaded", 503)


def test_queries_of_current_leave_no_gaps_in_the_state_stream(sim):
    key = sim.keys.arm_state("puma")
    sim.streams.wait(key, lambda s: True)
    mark = sim.streams.mark(key)
    before = sim.streams.samples[key][mark - 1]["sequence"]  # the latest state seen so far
    replies = []
    # by count, not for a fixed time: 50 queries spread over at least 10 states (the stream
    # runs at 20/s), however slow the machine
    deadline = time.monotonic() + 60
    while len(replies) < 50 or sim.streams.mark(key) - mark < 10:
        assert time.monotonic() < deadline, (len(replies), sim.streams.mark(key) - mark)
        replies.append(ask(sim, sim.keys.arm_op("puma", "current"))["sequence"])
        time.sleep(0.005)  # pacing the queries, not waiting for anything
    sim.streams.wait(key, lambda s: True)
    sequences = [s["sequence"] for s in sim.streams.samples[key][mark:]]
    assert len(sequences) >= 10 and len(replies) >= 50
    # The stream drops a sample rather than block (CongestionControl.DROP): on a loaded CI
    # machine one state of the first half second was lost on the way. So a few gaps are
    # losses; queries that took numbers from the stream would leave one per query (>= 40).
    lost = set(range(before + 1, sequences[-1] + 1)) - set(sequences)
    assert sequences == sorted(sequences) and len(lost) <= 2, sequences
    # a reply's sequence is that of the latest state published then: one the stream carried
    # (or lost), never older than a state already seen nor newer than one seen after it
    assert replies == sorted(replies) and before <= replies[0]
    assert replies[-1] <= sequences[-1]
    assert set(replies) <= {before, *sequences, *lost}, (before, replies, sequences)


@pytest.mark.parametrize("payload", [b"not json", b'{"x": NaN}', b"\xff\xfe", b"[[[[[["])
def test_the_read_only_queryables_ignore_the_payload(sim, payload):
    k = sim.keys
    for key, schema in ((k.arms(), "arm-list"), (k.arm_op("puma", "info"), "arm-info"),
                        (k.arm_op("redundant", "current"), "arm-state"),
                        (k.scene_objects(), "scene-objects")):
        messages.validate(schema, query(sim.session, key, payload=payload, timeout=30))
    with pytest.raises(NotFoundError):
        query(sim.session, k.arm_op("nope", "info"), payload=payload, timeout=30)


def test_a_preempted_move_reports_its_own_target(sim):
    home = test_arm_sim.HOME
    far = [home[0] + 1.0, *home[1:]]
    move, state = sim.keys.arm_op("puma", "move"), sim.keys.arm_state("puma")
    ask(sim, move, {"joints": home, "speed": 2.0})
    mark = sim.streams.mark(state)
    with ThreadPoolExecutor(1) as pool:
        slow = pool.submit(ask, sim, move, {"joints": far, "speed": 0.3})
        # the slow move started: the state stream shows the arm moving towards ``far``
        sim.streams.wait(state, lambda s: s["moving"] and np.allclose(s["target"], far),
                         since=mark)
        newer = ask(sim, move, {"joints": home, "speed": 2.0})
        reply = slow.result(timeout=30)
    assert (reply["outcome"], newer["outcome"]) == ("preempted", "settled")
    assert reply["target"] == pytest.approx(far) and newer["target"] == pytest.approx(home)
    assert reply["command"] < newer["command"]


def test_lenient_parsing_and_the_echo_stop_at_their_sizes():
    from sensorimotor_services.arm_sim.commands import ECHO_BYTES, echo, lenient

    def sized(n: int) -> bytes:  # a command of exactly n bytes
        head, tail = b'{"joints": [0], "id": "', b'"}'
        return head + b"x" * (n - len(head) - len(tail)) + tail

    at, over = sized(ECHO_BYTES), sized(ECHO_BYTES + 1)
    assert len(at) == ECHO_BYTES and lenient(at) == json.loads(at)
    assert lenient(over) is None
    assert echo(lenient(at), at) == json.loads(at)  # the command itself, parsed
    assert echo(None, at) == at.decode()  # whole text: not cut, no "..."
    assert echo(None, over) == over[:ECHO_BYTES].decode() + "..."


def test_lenient_parsing_keeps_what_strict_json_refuses_as_written():
    from sensorimotor.strict_json import MAX_INT_DIGITS
    from sensorimotor_services.arm_sim.commands import Refused, echo, lenient

    digits = "9" * MAX_INT_DIGITS
    assert lenient(f'{{"joints": [{digits}, -{digits}]}}'.encode())["joints"] == [
        int(digits), -int(digits)]
    assert lenient(f'{{"joints": [{digits}9]}}'.encode())["joints"] == [Refused(digits + "9")]
    raw = b'{"joints": [NaN, 1e999, 0.5], "speed": -Infinity}'
    assert echo(lenient(raw), raw) == {"joints": ["NaN", "1e999", 0.5], "speed": "-Infinity"}
    # a shape the refusal schema has no room for is echoed as text
    for raw in (b'{"joints": [[1, 2]]}', b'{"joints": [0], "extra": {"a": 1}}',
                b'{"joints": 1}', b"[0, 1]"):
        assert echo(lenient(raw), raw) == raw.decode(), raw


def test_a_refused_number_is_named_at_its_place_and_cut_when_long():
    from sensorimotor.service.errors import InvalidMessageError
    from sensorimotor_services.arm_sim.commands import command_id, lenient, located

    strict = InvalidMessageError("strict")
    whole = "1" + "0" * 19 + "e999"  # 24 characters: named whole
    long = "1" + "0" * 30 + "e999"
    error = located(strict, lenient(f'{{"joints": [0, {whole}]}}'.encode()))
    assert (error.code, error.where) == ("invalid_joints", "joints[1]")
    assert error.message.startswith(f"joints[1] is {whole}: it must be a finite number")
    error = located(strict, lenient(f'{{"joints": [0], "speed": {long}}}'.encode()))
    assert error.where == "speed" and error.message.startswith(f"speed is {long[:20]}...: ")
    for body in (None, [1], {"joints": [0, 1], "speed": 2}):  # nothing refused: as it was
        assert located(strict, body) is strict
    assert command_id({"id": "x" * 200}) == "x" * 128
    assert command_id({"id": 7}) is None and command_id(["id"]) is None


def test_stream_numbers_start_at_0_without_gaps_and_current_carries_the_latest():
    simulator = ArmSimulator(ZenohSettings(namespace="t"))
    assert simulator._last_sequence("t/arm/puma/state") is None  # none published yet
    assert [simulator._next_sequence("t/arm/puma/state") for _ in range(3)] == [0, 1, 2]
    assert simulator._last_sequence("t/arm/puma/state") == 2
    assert simulator._next_sequence("table") == 0  # each stream counts its own
    state = SimpleNamespace(time=0.0, joints=np.zeros(4), target=np.zeros(4), moving=False,
                            command=0, tool_position=np.zeros(3),
                            tool_orientation=np.array([0.0, 0.0, 0.0, 1.0]))
    simulator.world = SimpleNamespace(state=lambda name: state)
    assert simulator._state("redundant", 0)["sequence"] == 0
    assert "sequence" not in simulator._state("redundant", None)
