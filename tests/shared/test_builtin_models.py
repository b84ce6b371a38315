"""The built-in robot PSOMs: stable names, shapes, speed and accuracy by forward kinematics."""

from __future__ import annotations

import time

import numpy as np
import pytest

from sensorimotor import posture
from sensorimotor.errors import InvalidInputError
from sensorimotor.kinematics import puma
from sensorimotor.kinematics import redundant_arm as ra
from sensorimotor.models import BUILTIN_MODELS, build
from sensorimotor.models.spacing import axis_nodes
from sensorimotor.psom import PSOM, grid_points


def test_names_and_shapes_are_stable():
    assert set(BUILTIN_MODELS) == {"puma-ik", "puma-position", "redundant-arm", "hand-posture"}
    expected = {
        "puma-ik": ((3,) * 6, puma.PUMA_DIMS),
        "puma-position": ((5,) * 3, puma.POSITION_DIMS),
        "redundant-arm": ((5,) * 4, ra.ARM_DIMS),
        "hand-posture": ((3,) * 5, posture.DIMS),
    }
    for name, (shape, dims) in expected.items():
        model = build(name)
        assert model.grid_shape == shape and model.dims_ == dims
    with pytest.raises(InvalidInputError, match="puma-ik"):
        build("scara")


@pytest.mark.parametrize("name", sorted(BUILTIN_MODELS))
def test_factories_are_fast_and_prototypes_are_the_kinematics(name):
    t0 = time.perf_counter()
    model = BUILTIN_MODELS[name]()
    assert time.perf_counter() - t0 < 1.0
    s = grid_points(model.nodes)
    embed = {"puma-ik": puma.embed, "puma-position": puma.embed_position,
             "redundant-arm": ra.embed, "hand-posture": posture.embed}[name]
    np.testing.assert_allclose(model.prototypes_, embed(s))
    # The search box is the training box of joint angles.
    assert np.all(model.lower_ <= s.min(axis=0)) and np.all(model.upper_ >= s.max(axis=0))
    clone = PSOM.from_dict(model.to_dict())
    assert clone.content_hash() == model.content_hash()


def _complete_angles(model, targets, dims, n_joints):
    """Joint angles (B, n_joints) completed from targets (B, len(dims)) given by name."""
    X = np.full((len(targets), model.D), np.nan)
    for j, name in enumerate(dims):
        X[:, model.dims_.index(name)] = targets[:, j]
    return model.complete_batch(X, n_starts=2).x[:, :n_joints]


def test_puma_position_inverts_to_a_tenth_of_a_millimetre():
    rng = np.random.default_rng(7)
    q_true = puma.sample_joints(40, rng, 3)
    targets = puma.position(q_true)
    q = _complete_angles(build("puma-position"), targets, ["x", "y", "z"], 3)
    err = np.linalg.norm(puma.position(q) - targets, axis=1)
    assert err.mean() < 2e-4 and err.max() < 1e-3


def test_puma_ik_reaches_poses_with_small_position_nrms():
    rng = np.random.default_rng(8)
    q_true = puma.sample_joints(40, rng)
    w = puma.embed(q_true)
    model = build("puma-ik")
    X = w.copy()
    X[:, :6] = np.nan
    q = model.complete_batch(X).x[:, :6]
    err = np.linalg.norm(puma.fk(q).position - w[:, 6:9], axis=1)
    spread = np.sqrt(((w[:, 6:9] - w[:, 6:9].mean(0)) ** 2).sum(1).mean())
    assert np.sqrt((err**2).mean()) / spread < 0.045


def test_redundant_arm_positions_with_the_soft_joint_variance_constraint():
    targets = np.array([[0.0, 1.2, 0.0], [0.8, 1.6, -0.4], [-0.8, 0.8, 0.4]])
    model = build("redundant-arm")
    x, c = model.named_query(given={"x": 0, "y": 0, "z": 0, "joint_variance": 0.0},
                             weights={"joint_variance": 0.01})
    X = np.tile(x, (3, 1))
    X[:, 4:7] = targets
    q = model.complete_batch(X, c).x[:, :4]
    assert np.linalg.norm(ra.fk(q) - targets, axis=1).max() < 0.004
    np.testing.assert_allclose(q[:, 2], q[:, 3], atol=np.deg2rad(1.0))


@pytest.mark.parametrize("ranges, inset, match", [
    ([[1.0, 0.0]], 0.1, "low < high"),  # was accepted: the axis ran backwards
    ([[np.nan, 1.0]], 0.1, "low < high"),
    ([0.0, 1.0], 0.1, r"shape \(d, 2\)"),  # numpy's unpacking error before
    ([[0.0, 1.0], [0.0, 2.0]], "0.1", "numbers"),  # parsed as a number
    ([[0.0, 1.0], [0.0, 2.0]], [0.1, 0.1, 0.1], "one per axis"),
])
def test_bad_boxes_and_insets_are_refused(ranges, inset, match):
    with pytest.raises(InvalidInputError, match=match):
        axis_nodes(ranges, 3, "inset", inset)


def test_a_name_that_is_not_a_string_is_an_unknown_model():
    with pytest.raises(InvalidInputError, match="unknown built-in model"):  # TypeError before
        build(["puma-ik"])


def test_an_unknown_spacing_is_refused():
    with pytest.raises(InvalidInputError, match="unknown spacing"):
        axis_nodes([[0.0, 1.0]], 3, "random")


def test_puma_position_insets_by_node_count():
    """The validated insets for 3 and 5 nodes; any other node count gets 4 % per side."""
    from sensorimotor.models.builtin import puma_position

    lo, hi = puma.RANGES[0]
    for n, inset in ((3, 0.12), (5, 0.04), (4, 0.04)):
        first_axis = puma_position(n).nodes[0]
        np.testing.assert_allclose(first_axis[[0, -1]],
                                   [lo + inset * (hi - lo), hi - inset * (hi - lo)])


def test_search_boxes_are_the_training_boxes_exactly():
    """No margin beyond the joint ranges: bounds, not the grid hull widened."""
    for name, box in (("puma-ik", puma.RANGES), ("puma-position", puma.RANGES[:3]),
                      ("redundant-arm", ra.RANGES)):
        model = build(name)
        np.testing.assert_allclose(np.c_[model.lower_, model.upper_], box, err_msg=name)


def test_node_insets_of_puma_ik_and_redundant_arm():
    """puma-ik: 10 % per side; redundant-arm: theta0 nodes 18..162 deg (10 %), 4 % on the rest."""
    def borders(nodes):
        return np.array([[axis[0], axis[-1]] for axis in nodes])

    lo, hi = puma.RANGES[:, 0], puma.RANGES[:, 1]
    np.testing.assert_allclose(borders(build("puma-ik").nodes),
                               np.c_[lo + 0.1 * (hi - lo), hi - 0.1 * (hi - lo)])
    arm = borders(build("redundant-arm").nodes)
    np.testing.assert_allclose(np.rad2deg(arm[0]), [18.0, 162.0])
    lo, hi = ra.RANGES[1:, 0], ra.RANGES[1:, 1]
    np.testing.assert_allclose(arm[1:], np.c_[lo + 0.04 * (hi - lo), hi - 0.04 * (hi - lo)])


def test_chebyshev_and_equidistant_spacings_per_axis():
    ranges = [[0.0, 1.0], [-2.0, 2.0]]
    cheb = axis_nodes(ranges, 3, "chebyshev")
    np.testing.assert_allclose(cheb[0], 0.5 - 0.5 * np.cos([np.pi / 6, np.pi / 2, 5 * np.pi / 6]))
    np.testing.assert_allclose(cheb[1], 4 * cheb[0] - 2, atol=1e-12)  # the other span
    even = axis_nodes(ranges, 3, "equidistant")
    np.testing.assert_allclose(even, [[0.0, 0.5, 1.0], [-2.0, 0.0, 2.0]])
    np.testing.assert_allclose(axis_nodes(ranges, 3, "inset", 0.0), even)


@pytest.mark.parametrize("ranges, inset, match", [
    ([[0.0, 1.0]], 0.5, r"inset must be in \[0, 0.5\)"),  # every node at the centre
    ([[0.0, 1.0]], -0.1, r"inset must be in \[0, 0.5\)"),  # nodes outside the box
    ([[1.0, 1.0]], 0.1, "low < high"),  # an axis of no length
    (np.zeros((0, 2)), 0.1, r"shape \(d, 2\)"),  # no axis at all
])
def test_boxes_and_insets_at_the_borders_are_refused(ranges, inset, match):
    with pytest.raises(InvalidInputError, match=match):
        axis_nodes(ranges, 3, "inset", inset)
