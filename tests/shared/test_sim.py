"""The simulated workcell (sensorimotor.sim): joint checks, bounded-speed motion, FK, views."""

from __future__ import annotations

import dataclasses
import threading
import time
import warnings

import numpy as np
import pybullet as p
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sensorimotor.kinematics import puma, redundant_arm
from sensorimotor.scenes.layout import Region, random_layout
from sensorimotor.sim import (
    JointCommandError,
    SimArgumentError,
    SimClosedError,
    SimWorld,
    UnknownSimArmError,
    check_joints,
    default_arms,
    step_towards,
)

LIMITS = np.array([[-1.0, 1.0], [0.0, 2.0], [-3.0, 0.0]])


@pytest.fixture(scope="module")
def world():
    layout = random_layout(np.random.default_rng(2), ["duck", "mug", "torus"],
                           Region((0.5, 0.0), (0.15, 0.15)))
    with SimWorld(layout=layout) as w:
        yield w


@settings(max_examples=80, deadline=None)
@given(start=st.lists(st.floats(-3, 3), min_size=3, max_size=3),
       goal=st.lists(st.floats(-3, 3), min_size=3, max_size=3),
       speed=st.floats(0.1, 5.0), dt=st.floats(0.001, 0.1))
def test_step_towards_is_bounded_straight_and_exact(start, goal, speed, dt):
    start, goal = np.array(start), np.array(goal)
    q = step_towards(start, goal, speed, dt)
    assert np.abs(q - start).max() <= speed * dt + 1e-12
    if np.abs(goal - start).max() <= speed * dt:
        assert np.array_equal(q, goal)
    else:  # on the straight line from start to goal
        t = np.abs(q - start).max() / np.abs(goal - start).max()
        assert np.allclose(q, start + t * (goal - start), atol=1e-9)


def test_check_joints_names_the_fault():
    assert np.array_equal(check_joints([0.5, 1.0, -1.0], LIMITS), [0.5, 1.0, -1.0])
    for bad, where in (([0.5, 1.0], "joints"), ([0.5, np.nan, -1.0], "joints[1]"),
                       ([0.5, 1.0, np.inf], "joints[2]"), ([1.5, 1.0, -1.0], "joints[0]"),
                       ([[0.5, 1.0, -1.0]], "joints"), (["a", 1, 2], "joints")):
        with pytest.raises(JointCommandError) as info:
            check_joints(bad, LIMITS)
        assert info.value.where == where
    with pytest.raises(JointCommandError, match=r"outside the limits \[-1.0000, 1.0000\]"):
        check_joints([1.5, 1.0, -1.0], LIMITS)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no overflow warning in the service's log either
        with pytest.raises(JointCommandError, match=r"joints\[0\] = 1e\+308 rad \(inf deg\)"):
            check_joints([1e308, 1.0, -1.0], LIMITS)


def test_world_fk_matches_the_kinematics_in_the_world_frame(world):
    rng = np.random.default_rng(0)
    puma_spec, red_spec = default_arms()
    for q in puma.sample_joints(5, rng):
        pos, quat = world.fk("puma", q)
        assert np.allclose(pos, puma_spec.to_world(puma.position(q))[0], atol=1e-6)
        assert np.isclose(np.linalg.norm(quat), 1.0)
    for q in redundant_arm.sample_joints(5, rng):
        pos, _ = world.fk("redundant", q)
        assert np.allclose(pos, red_spec.to_world(redundant_arm.fk(q))[0], atol=1e-6)
    assert np.allclose(red_spec.to_base(red_spec.to_world([[1.0, 2.0, 0.5]])), [1.0, 2.0, 0.5])
    with pytest.raises(UnknownSimArmError):
        world.fk("scara", [0.0])


def test_commands_move_at_bounded_speed_and_bad_ones_move_nothing(world):
    start = world.state("puma")
    assert not start.moving
    with pytest.raises(JointCommandError):
        world.command("puma", [0.0] * 5)
    with pytest.raises(JointCommandError):
        world.command("puma", [*puma.HOME[:5], np.deg2rad(300.0)])
    with pytest.raises(JointCommandError):
        world.command("puma", puma.HOME, speed=99.0)
    world.step(0.1)
    assert np.array_equal(world.state("puma").joints, start.joints)  # nothing moved
    target = puma.HOME.copy()
    command = world.command("puma", target, speed=1.5)
    distance = np.abs(target - start.joints).max()
    steps = 0
    previous = start.joints
    while not world.settled("puma"):
        world.step(0.02)
        now = world.state("puma").joints
        assert np.abs(now - previous).max() <= 1.5 * 0.02 + 1e-12
        previous = now
        steps += 1
    assert steps == int(np.ceil(distance / (1.5 * 0.02) - 1e-9))
    state = world.state("puma")
    assert np.array_equal(state.joints, target) and state.command == command
    assert np.allclose(state.tool_position, world.fk("puma", target)[0], atol=1e-9)


def test_wait_settled_sees_settling_preemption_and_timeout(world):
    command = world.command("redundant", [1.2, 0.6, -0.5, -0.5])
    assert world.wait_settled("redundant", command, 0.01) == "timeout"
    outcome = {}

    def waiter():
        outcome["first"] = world.wait_settled("redundant", command, 5.0)

    thread = threading.Thread(target=waiter)
    thread.start()
    world.step(0.05)
    newer = world.command("redundant", [1.3, 0.6, -0.5, -0.5])
    thread.join(5.0)
    assert outcome["first"] == "preempted"
    while not world.settled("redundant"):
        world.step(0.05)
    assert world.wait_settled("redundant", newer, 0.01) == "settled"


def test_parked_arms_stay_out_of_the_table_camera(world):
    for spec in default_arms():
        world.command(spec.name, spec.park)
    while not all(world.settled(n) for n in world.arm_names):
        world.step(0.05)
    cam = world.table.overhead_camera()
    with world.lock:
        _, _, _, _, seg = p.getCameraImage(
            cam.width, cam.height, viewMatrix=cam.view_matrix.T.ravel().tolist(),
            projectionMatrix=cam.projection_matrix.T.ravel().tolist(),
            renderer=p.ER_TINY_RENDERER, physicsClientId=world.client)
    seen = set(np.unique(np.asarray(seg)).tolist())
    assert not seen & set(world.arm_bodies.values())
    objects = world.objects()
    assert [o.class_name for o in objects] == ["duck", "mug", "torus"]
    assert all(np.isclose(o.position[2], world.table_height) for o in objects)


@pytest.mark.parametrize("dt", [float("nan"), -5.0, float("inf"), "0.1", True])
def test_a_bad_time_step_is_refused_and_moves_nothing(world, dt):
    """step(nan) made every joint and the clock NaN for good; step(-5) drove the arm past
    its limits (12.6 rad) and ran the clock backwards."""
    command = world.command("puma", np.zeros(6))
    before, clock = world.state("puma").joints, world.time
    with pytest.raises(SimArgumentError, match="time step"):
        world.step(dt)
    np.testing.assert_array_equal(world.state("puma").joints, before)
    assert world.time == clock
    while not world.settled("puma"):
        world.step(0.05)
    assert world.wait_settled("puma", command, 0.0) == "settled"


@pytest.mark.parametrize("joints, match", [
    ([True, False, False, False, False, False], "booleans"),  # True was 1 rad
    (["0.1", "0", "0", "0", "0", "0"], "text"),  # numbers as text were parsed
])
def test_joints_that_are_not_numbers_are_refused(world, joints, match):
    with pytest.raises(JointCommandError, match=match):
        world.command("puma", joints)


def test_a_speed_that_is_not_a_number_is_a_joint_command_error(world):
    with pytest.raises(JointCommandError, match="speed"):  # a bare ValueError before
        world.command("puma", np.zeros(6), speed="fast")


def test_waiting_for_a_command_never_issued_is_refused(world):
    """It answered "preempted" for an id the arm had never been given."""
    latest = world.command("puma", np.zeros(6))
    with pytest.raises(SimArgumentError, match="never|commands 1"):
        world.wait_settled("puma", latest + 5, 0.0)


def test_two_arms_of_one_name_are_refused():
    arm = default_arms()[0]
    with pytest.raises(SimArgumentError, match="one name"):
        SimWorld(arms=[arm, arm])


def test_a_closed_world_says_so_and_close_waits_for_a_call_in_progress():
    """close() did not take the lock (a render in progress then got a bare pybullet.error),
    and after it state() and step() raised pybullet.error while command() was accepted."""
    world = SimWorld()
    entered, release = threading.Event(), threading.Event()
    closed = threading.Event()

    def hold_the_lock():
        with world.lock:
            entered.set()
            release.wait(5.0)
            world.state("puma")  # must still work: close waits for the lock

    holder = threading.Thread(target=hold_the_lock)
    holder.start()
    assert entered.wait(5.0)
    closer = threading.Thread(target=lambda: (world.close(), closed.set()))
    closer.start()
    assert not closed.wait(0.2)  # blocked behind the call in progress
    release.set()
    holder.join(5.0)
    assert closed.wait(5.0)
    closer.join(5.0)
    for call in (lambda: world.state("puma"), lambda: world.step(0.1),
                 lambda: world.command("puma", np.zeros(6))):
        with pytest.raises(SimClosedError, match="closed"):
            call()
    world.close()  # twice is fine


def test_check_joints_forgives_rounding_at_a_limit_and_clips_to_it():
    q = check_joints([1.0 + 1e-10, -1e-10, -1.0], LIMITS)  # e.g. a limit read back from text
    assert q.tolist() == [1.0, 0.0, -1.0]
    with pytest.raises(JointCommandError) as info:
        check_joints([1.0, -1e-8, -1.0], LIMITS)  # beyond the rounding allowance
    assert info.value.where == "joints[1]"


def test_check_joints_refuses_a_numpy_boolean_array():
    for joints in (np.array([True, False, False]), [np.True_, 0.5, -1.0]):
        with pytest.raises(JointCommandError, match="booleans"):
            check_joints(joints, LIMITS)


def test_a_step_exactly_as_long_as_the_distance_lands_on_the_target():
    """``current + delta * 1.0`` can miss the target by a rounding error (here
    2.6099999999999994): the arm would never be settled on its target."""
    start, goal = np.array([0.26, 0.0]), np.array([2.61, 1.0])
    q = step_towards(start, goal, 2.61 - 0.26, 1.0)
    assert np.array_equal(q, goal)


def test_a_command_without_speed_moves_at_full_speed_again(world):
    arm = "redundant"
    max_speed = world.spec(arm).max_speed
    world.command(arm, [1.2, 0.6, -0.5, -0.5])
    while not world.settled(arm):
        world.step(0.05)
    world.command(arm, [1.6, 0.6, -0.5, -0.5], speed=0.1)  # slowly...
    world.step(0.1)
    before = world.state(arm).joints
    world.command(arm, [0.8, 0.6, -0.5, -0.5])  # ...then no speed: the arm's max_speed
    world.step(0.1)
    moved = np.abs(world.state(arm).joints - before).max()
    assert moved == pytest.approx(max_speed * 0.1, rel=1e-9)


def test_the_clock_advances_by_each_step_and_a_zero_step_is_allowed(world):
    world.command("puma", [*puma.HOME[:5], 0.5])
    clock, joints = world.time, world.state("puma").joints
    world.step(0.0)  # nothing moves, nothing is refused
    assert world.time == clock and np.array_equal(world.state("puma").joints, joints)
    world.step(0.25)
    assert world.time == pytest.approx(clock + 0.25, abs=1e-12)
    assert world.state("puma").time == world.time


def test_command_zero_was_never_issued(world):
    world.command("puma", np.zeros(6))
    with pytest.raises(SimArgumentError, match="commands 1"):
        world.wait_settled("puma", 0, 0.0)


def test_fk_leaves_the_arm_in_the_world_where_it_is(world):
    before = world.state("puma")
    world.fk("puma", [0.5, 0.9, -2.5, 0.3, 0.4, 0.2])
    after = world.state("puma")
    np.testing.assert_array_equal(after.joints, before.joints)
    np.testing.assert_array_equal(after.tool_position, before.tool_position)
    np.testing.assert_array_equal(after.tool_orientation, before.tool_orientation)


def test_the_limits_given_out_are_a_copy(world):
    limits = world.limits("puma")
    limits[:] = 0.0
    assert np.array_equal(world.limits("puma"), default_arms()[0].limits)


def test_a_turned_base_and_a_close_that_ends_a_wait():
    """Both default arms stand unturned (base_yaw 0), so only a turned arm tells whether
    to_world/to_base turn the right way (the way pybullet places the base)."""
    spec = dataclasses.replace(default_arms()[1], name="turned", base_yaw=0.7)
    world = SimWorld(arms=[spec])
    try:
        q = [1.4, 0.7, -0.6, -0.6]
        position, _ = world.fk("turned", q)
        assert np.allclose(position, spec.to_world(redundant_arm.fk(q))[0], atol=1e-6)
        assert np.allclose(spec.to_base([position])[0], redundant_arm.fk(q), atol=1e-6)
        command = world.command("turned", q, speed=0.01)  # far: it never settles here
        outcome = {}

        def waiter():
            try:
                world.wait_settled("turned", command, 30.0)
            except SimClosedError as exc:
                outcome["error"] = exc

        thread = threading.Thread(target=waiter)
        thread.start()
        deadline = time.monotonic() + 10
        while not world._changed._waiters:  # until the waiter waits on the condition
            assert time.monotonic() < deadline and thread.is_alive()
            time.sleep(0.005)
        started = time.monotonic()
        world.close()
        thread.join(10.0)
        assert not thread.is_alive() and isinstance(outcome.get("error"), SimClosedError)
        assert time.monotonic() - started < 5.0  # ended by the close, not by its timeout
    finally:
        world.close()


def test_a_newer_command_wakes_a_waiter_at_once(world):
    """Without a notification the waiter saw the preemption only at its timeout (or at the
    next step of the world)."""
    command = world.command("redundant", [2.5, 0.6, -0.5, -1.5], speed=0.01)  # a long move
    outcome = {}
    thread = threading.Thread(target=lambda: outcome.update(
        first=world.wait_settled("redundant", command, 30.0)))
    thread.start()
    deadline = time.monotonic() + 10
    while not world._changed._waiters:  # until the waiter waits on the condition
        assert time.monotonic() < deadline and thread.is_alive()
        time.sleep(0.005)
    world.command("redundant", [1.2, 0.6, -0.5, -0.5])
    thread.join(5.0)
    assert not thread.is_alive() and outcome["first"] == "preempted"
