"""Forward kinematics of both arms against known poses, invariants and pybullet on the URDFs."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from sensorimotor.errors import InvalidInputError
from sensorimotor.kinematics import puma, urdf
from sensorimotor.kinematics import redundant_arm as ra
from sensorimotor.kinematics.bullet import BulletArm, IKSettings
from sensorimotor.kinematics.errors import (
    JointArrayShapeError,
    JointArrayValueError,
    SamplingArgumentError,
    UnknownArmError,
)

angles6 = arrays(float, (6,), elements=st.floats(-np.pi, np.pi))
angles4 = arrays(float, (4,), elements=st.floats(-np.pi, np.pi))


def test_puma_zero_pose_matches_corke_puma560():
    pose = puma.fk(np.zeros(6))
    np.testing.assert_allclose(pose.position, [0.4521, -0.15005, 0.4318], atol=1e-12)
    np.testing.assert_allclose(pose.approach, [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(pose.normal, [1, 0, 0], atol=1e-12)


def test_puma_home_and_training_box_lie_inside_joint_limits():
    assert np.all(puma.RANGES[:, 0] >= puma.JOINT_LIMITS[:, 0])
    assert np.all(puma.RANGES[:, 1] <= puma.JOINT_LIMITS[:, 1])
    np.testing.assert_allclose(puma.RANGES[:, 1] - puma.RANGES[:, 0], np.pi / 2)
    # The nominal home (0, pi/4, pi, 0, pi/4, 0) and ours give the same pose.
    nominal = puma.fk(np.array([0, np.pi / 4, np.pi, 0, np.pi / 4, 0]))
    for a, b in zip(puma.fk(puma.HOME), nominal, strict=True):
        np.testing.assert_allclose(a, b, atol=1e-12)


@settings(max_examples=50, deadline=None)
@given(angles6, angles6)
def test_puma_wrist_centre_depends_on_first_three_joints_only(q, other):
    mixed = np.concatenate([q[:3], other[3:]])
    np.testing.assert_allclose(puma.fk(q).position, puma.fk(mixed).position, atol=1e-12)
    np.testing.assert_allclose(puma.position(q[:3]), puma.fk(q).position, atol=1e-12)


@settings(max_examples=50, deadline=None)
@given(angles6)
def test_puma_rotation_is_orthonormal_and_vectors_are_its_columns(q):
    rot = puma.rotation(q)
    np.testing.assert_allclose(rot @ rot.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(rot) == pytest.approx(1.0)
    pose = puma.fk(q)
    np.testing.assert_allclose(rot[:, 2], pose.approach)
    np.testing.assert_allclose(rot[:, 0], pose.normal)


def test_puma_embedding_order_and_batch_shape():
    q = puma.sample_joints(5, np.random.default_rng(0))
    w = puma.embed(q)
    assert w.shape == (5, 15) and len(puma.PUMA_DIMS) == 15
    pose = puma.fk(q)
    np.testing.assert_array_equal(w[:, :6], q)
    np.testing.assert_array_equal(w[:, 6:9], pose.position)
    np.testing.assert_array_equal(w[:, 9:12], pose.approach)
    np.testing.assert_array_equal(w[:, 12:], pose.normal)
    assert puma.embed(q[0]).shape == (15,)
    assert puma.embed_position(q[:, :3]).shape == (5, 6)


def test_joint_arrays_of_wrong_shape_are_refused():
    with pytest.raises(JointArrayShapeError, match=r"\(B, 6\)"):
        puma.fk(np.zeros((2, 5)))
    with pytest.raises(JointArrayShapeError):
        ra.fk(np.zeros(3))


def test_redundant_arm_known_poses():
    np.testing.assert_allclose(ra.fk(np.zeros(4)), [2.5, 0, 0], atol=1e-12)
    up = np.deg2rad([90, 90, -90, 0])  # base link up, the rest horizontal, along +y
    np.testing.assert_allclose(ra.fk(up), [0, 1.5, 1.0], atol=1e-12)
    np.testing.assert_allclose(ra.features(up), [np.pi**2 / 16, 0.0, np.pi / 2], atol=1e-12)
    down = np.deg2rad([0, 90, -90, -90])  # distal link straight down
    assert ra.features(down)[2] == pytest.approx(0.0)


@settings(max_examples=50, deadline=None)
@given(angles4)
def test_redundant_arm_links_keep_their_lengths_and_plane(q):
    pts = ra.link_points(q)
    np.testing.assert_allclose(np.linalg.norm(np.diff(pts, axis=0), axis=1), ra.LINK_LENGTHS)
    normal = np.array([-np.sin(q[0]), np.cos(q[0]), 0.0])  # the arm plane contains z
    np.testing.assert_allclose(pts @ normal, 0.0, atol=1e-12)
    w = ra.embed(q)
    assert w.shape == (10,) and len(ra.ARM_DIMS) == 10
    assert w[7] == pytest.approx(((q[2] - q[3]) / 2) ** 2)


def test_urdf_has_one_revolute_joint_per_dof_and_a_fixed_tool():
    for arm, n in (("puma560", 6), ("redundant_arm", 4)):
        root = ET.fromstring(urdf.urdf_text(arm))
        kinds = [j.get("type") for j in root.iter("joint")]
        assert kinds == ["revolute"] * n + ["fixed"]
    with pytest.raises(UnknownArmError):
        urdf.urdf_text("scara")


def test_write_urdf_to_a_given_path(tmp_path):
    path = urdf.write_urdf("puma560", tmp_path / "p.urdf")
    assert path.read_text().startswith("<?xml")


@pytest.mark.parametrize("arm", ["puma560", "redundant_arm"])
def test_pybullet_link_frame_agrees_with_numpy_fk_on_1000_random_poses(arm):
    rng = np.random.default_rng(1)
    n = puma.N_JOINTS if arm == "puma560" else ra.N_JOINTS
    q = rng.uniform(-np.pi, np.pi, size=(1000, n))
    with BulletArm(arm) as sim:
        pos, rot = sim.fk(q)
    if arm == "puma560":
        pose = puma.fk(q)
        np.testing.assert_allclose(pos, pose.position, atol=1e-6, rtol=0)
        np.testing.assert_allclose(rot[:, :, 2], pose.approach, atol=1e-6, rtol=0)
        np.testing.assert_allclose(rot[:, :, 0], pose.normal, atol=1e-6, rtol=0)
    else:
        np.testing.assert_allclose(pos, ra.fk(q), atol=1e-6, rtol=0)


def test_pybullet_position_ik_on_the_puma_reaches_targets():
    rng = np.random.default_rng(2)
    targets = puma.fk(puma.sample_joints(20, rng)).position
    with BulletArm("puma560") as sim:
        q, seconds = sim.ik(targets, puma.HOME)
    err = np.linalg.norm(puma.fk(q).position - targets, axis=1)
    assert err.max() < 1e-3 and seconds > 0


JOINT_FUNCTIONS = [
    (puma.fk, 6), (puma.dh_transforms, 6), (puma.position, 6), (puma.position, 3),
    (puma.embed, 6), (puma.embed_position, 3), (puma.rotation, 6), (ra.fk, 4),
    (ra.link_points, 4), (ra.link_elevations, 4), (ra.features, 4), (ra.embed, 4)]


@pytest.mark.parametrize("func,n", JOINT_FUNCTIONS)
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_joint_angles_are_refused(func, n, bad):
    q = np.zeros((3, n))
    q[1, n - 1] = bad
    with pytest.raises(JointArrayValueError, match="finite") as info:
        func(q)
    assert isinstance(info.value, InvalidInputError)
    with pytest.raises(JointArrayValueError):
        func(q[1])


@pytest.mark.parametrize("func,n", JOINT_FUNCTIONS)
def test_non_numeric_and_ragged_joint_arrays_raise_the_package_error(func, n):
    with pytest.raises(JointArrayValueError):
        func(["a"] * n)
    with pytest.raises(JointArrayValueError):
        func([[0.0] * n, [0.0] * (n - 1)])


@pytest.mark.parametrize("bad", [0.5, np.zeros(4), np.zeros((2, 2, 3)), np.zeros((2, 0))])
def test_puma_position_refuses_other_shapes(bad):
    with pytest.raises(JointArrayShapeError, match=r"\(B, 3\) or \(3,\) or \(B, 6\)"):
        puma.position(bad)


@pytest.mark.parametrize("sample,args", [(puma.sample_joints, ()), (puma.sample_joints, (3,)),
                                         (ra.sample_joints, ())])
def test_sample_joints_accepts_int_seeds_none_and_generators(sample, args):
    a = sample(4, 0, *args)
    np.testing.assert_array_equal(a, sample(4, np.random.default_rng(0), *args))
    assert sample(4, None, *args).shape == a.shape
    assert sample(0, 1, *args).shape == (0, a.shape[1])


@pytest.mark.parametrize("call", [
    lambda: puma.sample_joints(-1, np.random.default_rng(0)),
    lambda: ra.sample_joints(-1, np.random.default_rng(0)),
    lambda: puma.sample_joints(2.5, 0), lambda: ra.sample_joints("3", 0),
    lambda: puma.sample_joints(3, -1), lambda: ra.sample_joints(3, "seed"),
    lambda: puma.sample_joints(3, 0, 7), lambda: puma.sample_joints(3, 0, n_joints=0),
    lambda: puma.sample_joints(3, 0, n_joints=2.0)])
def test_sample_joints_refuses_bad_arguments(call):
    with pytest.raises(SamplingArgumentError) as info:
        call()
    assert isinstance(info.value, InvalidInputError)


@pytest.mark.parametrize("func,n", JOINT_FUNCTIONS)
def test_complex_and_numeric_string_joint_arrays_are_refused(func, n):
    """numpy's float cast dropped the imaginary part (a warning) and parsed "0.5" as 0.5."""
    with pytest.raises(JointArrayValueError, match="real numbers"):
        func(np.zeros(n) + 1j)
    with pytest.raises(JointArrayValueError, match="real numbers"):
        func(["0.5"] * n)
    assert np.allclose(func(np.zeros(n, dtype=np.float32)), func([0] * n))  # real: as before


@pytest.mark.parametrize("arm, limits", [("puma560", puma.JOINT_LIMITS),
                                         ("redundant_arm", ra.RANGES)])
def test_urdf_joint_limits_are_the_arms_limits_low_then_high(arm, limits):
    """The PUMA's URDF carries its joint limits (not the training box); the redundant arm's
    its training box."""
    root = ET.fromstring(urdf.urdf_text(arm))
    found = [(float(j.find("limit").get("lower")), float(j.find("limit").get("upper")))
             for j in root.iter("joint") if j.get("type") == "revolute"]
    np.testing.assert_array_equal(found, limits)


def test_pybullet_ik_starts_every_target_from_the_given_start():
    """The solves start from ``start``, whatever pose the arm was left in before."""
    rng = np.random.default_rng(3)
    targets = puma.fk(puma.sample_joints(4, rng)).position
    answers = []
    with BulletArm("puma560") as sim:
        for left_in in (np.zeros(6), puma.HOME + 0.3):
            sim.set_joints(left_in)
            answers.append(sim.ik(targets, puma.HOME, settings=IKSettings(max_iterations=3))[0])
    np.testing.assert_allclose(answers[0], answers[1], atol=1e-12)


def test_pybullet_ik_with_orientations_reaches_the_orientation_too():
    rng = np.random.default_rng(4)
    q_true = puma.sample_joints(10, rng)
    pose = puma.fk(q_true)
    with BulletArm("puma560") as sim:
        q, _ = sim.ik(pose.position, puma.HOME, orientations=puma.rotation(q_true),
                      settings=IKSettings(max_iterations=200))
        free, _ = sim.ik(pose.position, puma.HOME)
    reached = puma.fk(q)
    assert np.linalg.norm(reached.position - pose.position, axis=1).max() < 1e-3
    assert np.abs(reached.approach - pose.approach).max() < 1e-2
    assert np.abs(puma.fk(free).approach - pose.approach).max() > 0.1  # it made a difference


def test_joint_limits_and_training_boxes_are_corkes_and_the_papers():
    np.testing.assert_allclose(np.rad2deg(puma.JOINT_LIMITS),
                               [[-160, 160], [-45, 225], [-225, 45], [-110, 170], [-100, 100],
                                [-266, 266]])
    np.testing.assert_allclose(np.rad2deg(ra.RANGES), [[0, 180], [0, 120], [-120, 0], [-120, 0]])


def test_pybullet_defaults_are_the_call_without_arguments():
    import pybullet

    targets = puma.fk(puma.sample_joints(3, np.random.default_rng(5))).position
    with BulletArm("puma560") as sim:
        q, _ = sim.ik(targets, puma.HOME, settings=IKSettings.pybullet_defaults())
        for target, row in zip(targets, q, strict=True):
            sim.set_joints(puma.HOME)
            bare = pybullet.calculateInverseKinematics(sim.body, sim.tool_link, target.tolist(),
                                                       physicsClientId=sim.client)
            np.testing.assert_array_equal(row, bare[:sim.n_joints])
