"""Hand posture from four fingertips: the PSOM, the estimator and its remedies, the metrics."""

from __future__ import annotations

import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sensorimotor.errors import InvalidInputError
from sensorimotor.hand import ParamRanges, fingertips, fingertips_world, sample_params
from sensorimotor.models import build
from sensorimotor.posture import (
    DIMS,
    TIP_FINGERS,
    EstimatorConfigError,
    EstimatorNotFittedError,
    ObservationShapeError,
    PostureEstimator,
    embed,
    hand_posture_psom,
    observed_tips,
    param_errors,
    posture_box,
    reprojection_error,
    tip_error_3d,
)
from sensorimotor.psom import grid_points

# A validation hand (seed 321, index 119) where the one-start search ends in the mirror
# minimum, 45 mm off in 3-D, while the true posture's minimum has a 100x smaller residual.
MIRROR_CASE = np.array([0.1062, 0.0435, 0.0577, 0.2104, -0.1309])


@pytest.fixture(scope="module")
def psom():
    return hand_posture_psom()


@pytest.fixture(scope="module")
def estimators(psom):
    return {remedy: PostureEstimator(remedy).fit(None if remedy == "ensemble" else psom)
            for remedy in ("single", "multistart", "restart", "ensemble")}


def test_dimensions_are_fixed_and_prototypes_are_the_forward_transform(psom):
    assert DIMS == ["open", "fist", "grip", "roll", "pitch", "thumb_u", "thumb_v", "index_u",
                    "index_v", "middle_u", "middle_v", "little_u", "little_v"]
    assert psom.grid_shape == (3,) * 5 and psom.D == 13 and psom.dims_ == DIMS
    nodes = grid_points(psom.nodes)
    np.testing.assert_allclose(psom.prototypes_[:, :5], nodes)
    np.testing.assert_allclose(psom.prototypes_[:, 5:].reshape(-1, 4, 2),
                               fingertips(nodes)[:, list(TIP_FINGERS)])
    box = posture_box()
    np.testing.assert_allclose(np.c_[psom.lower_, psom.upper_], box)
    assert np.all(nodes.min(0) > box[:, 0]) and np.all(nodes.max(0) < box[:, 1])  # inset


def test_builtin_model_is_fast_and_the_same():
    t0 = time.perf_counter()
    model = build("hand-posture")
    assert time.perf_counter() - t0 < 2.0
    assert model.content_hash() == hand_posture_psom().content_hash()
    assert model.n_starts == 8


def test_estimator_recovers_grid_node_postures_exactly(psom, estimators):
    nodes = grid_points(psom.nodes)[np.random.default_rng(0).choice(243, 40, replace=False)]
    for remedy in ("single", "multistart"):
        est = estimators[remedy].estimate(observed_tips(nodes))
        np.testing.assert_allclose(est.params, nodes, atol=1e-6)
        assert est.residual.max() < 1e-9


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), noise=st.sampled_from([0.0, 1.0, 3.0]))
def test_remedies_never_return_a_higher_residual_than_a_single_start(estimators, seed, noise):
    truth = sample_params(8, rng=seed, placement=False)
    obs = observed_tips(truth) + noise * np.random.default_rng(seed).normal(size=(8, 4, 2))
    single = estimators["single"].estimate(obs).residual
    for remedy in ("multistart", "restart"):
        res = estimators[remedy].estimate(obs).residual
        assert np.all(res <= single * (1 + 1e-9) + 1e-12), remedy


def test_the_mirror_minimum_of_one_start_is_removed_by_the_multistart(estimators):
    obs = observed_tips(MIRROR_CASE[None])
    single = estimators["single"].estimate(obs)
    multi = estimators["multistart"].estimate(obs)
    assert tip_error_3d(single.params, MIRROR_CASE[None])[0] > 20.0
    assert tip_error_3d(multi.params, MIRROR_CASE[None])[0] < 5.0
    assert multi.residual[0] < 0.1 * single.residual[0]
    # Both reproject within about a pixel: the image barely tells the two apart.
    assert reprojection_error(single.params, obs)[0] < 1.5
    assert np.sign(single.params[0, 4]) != np.sign(MIRROR_CASE[4])  # pitch tilted the other way


def test_exact_tips_give_sub_pixel_reprojection(psom, estimators):
    truth = sample_params(60, rng=5, placement=False)
    obs = observed_tips(truth)
    est = estimators["multistart"].estimate(obs)
    rep = reprojection_error(est.params, obs)
    assert np.median(rep) < 0.6 and rep.max() < 3.0
    assert np.mean(tip_error_3d(est.params, truth) > 20.0) == 0.0
    # The reported tips are the PSOM's own at the estimate, and their residual is reported.
    np.testing.assert_allclose(est.tips.reshape(60, 8), psom.value(est.params)[:, 5:], atol=1e-9)
    np.testing.assert_allclose(est.residual, ((est.tips - obs) ** 2).sum(axis=(1, 2)), rtol=1e-6,
                               atol=1e-12)
    assert np.all(est.searches == 8)


def test_restart_searches_again_only_above_the_threshold(psom):
    truth = sample_params(30, rng=9, placement=False)
    obs = observed_tips(truth)
    est = PostureEstimator("restart", restart_residual=0.5).fit(psom).estimate(obs)
    assert np.all(np.isin(est.searches, [1, 9]))
    never = PostureEstimator("restart", restart_residual=1e9).fit(psom).estimate(obs)
    assert np.all(never.searches == 1)


def test_ensemble_has_three_members_trained_on_different_grids(estimators):
    est = estimators["ensemble"]
    assert est.samples == 3 * 243
    hashes = {p.content_hash() for p in est.psoms_}
    assert len(hashes) == 3


def test_metrics_vanish_at_the_truth_and_scale_with_the_range():
    truth = sample_params(5, rng=1, placement=False)
    np.testing.assert_allclose(reprojection_error(truth, observed_tips(truth)), 0.0, atol=1e-12)
    np.testing.assert_allclose(tip_error_3d(truth, truth), 0.0, atol=1e-12)
    off = truth.copy()
    off[:, 3] += np.radians(8.0)  # a tenth of the 80 deg roll range
    pe = param_errors(off, truth)
    np.testing.assert_allclose(pe[:, 3], 0.1)
    np.testing.assert_allclose(np.delete(pe, 3, axis=1), 0.0)
    assert np.all(tip_error_3d(off, truth) > 1.0)
    np.testing.assert_allclose(embed(truth)[:, 5:].reshape(5, 4, 2), observed_tips(truth))


def test_bad_input_and_options_are_refused(estimators):
    est = estimators["multistart"]
    for bad in (np.zeros((3, 5, 2)), np.zeros((2, 7)), np.full((1, 8), np.nan)):
        with pytest.raises(ObservationShapeError):
            est.estimate(bad)
    assert issubclass(ObservationShapeError, InvalidInputError)
    assert est.estimate(np.zeros((4, 2)) + 40).params.shape == (1, 5)  # one hand
    with pytest.raises(EstimatorConfigError, match="remedy"):
        PostureEstimator("vote")
    with pytest.raises(EstimatorConfigError, match="n_starts"):
        PostureEstimator(n_starts=0)
    with pytest.raises(EstimatorNotFittedError, match="fit"):
        PostureEstimator().estimate(np.zeros((1, 8)))


@pytest.mark.parametrize("kwargs, match", [
    ({"n_starts": "a"}, "n_starts"), ({"n_starts": 2.7}, "n_starts"),
    ({"n_starts": True}, "n_starts"), ({"restart_residual": "a"}, "restart_residual"),
    ({"remedy": "ensemble", "ensemble_insets": None}, "ensemble_insets"),
])
def test_options_of_the_wrong_kind_are_config_errors(kwargs, match):
    """These raised ValueError/TypeError from int() or a comparison, or 2.7 became 2."""
    with pytest.raises(EstimatorConfigError, match=match):
        PostureEstimator(**kwargs)


def test_fit_refuses_something_that_is_not_a_psom():
    with pytest.raises(EstimatorConfigError, match="PSOM"):
        PostureEstimator().fit("hand-posture")


def test_fit_refuses_a_psom_of_another_model():
    """It was accepted, and estimate() then failed about a 13-component vector."""
    with pytest.raises(EstimatorConfigError, match="dims"):
        PostureEstimator().fit(build("puma-position"))


@pytest.mark.parametrize("tips, match", [
    (np.ones((4, 2)) * (1 + 1j), "complex"),  # the imaginary part was dropped
    ([["10", "20"]] * 4, "text"),  # parsed as numbers
    (np.full((4, 2), 1e200), "within"),  # a posture with residual inf, no error
])
def test_fingertips_that_are_not_pixel_positions_are_refused(estimators, tips, match):
    with pytest.raises(ObservationShapeError, match=match):
        estimators["single"].estimate(tips)


def test_more_starts_than_nodes_count_as_one_per_node(psom):
    est = PostureEstimator("multistart", n_starts=300).fit(psom)
    assert est.estimate(observed_tips(MIRROR_CASE[None])).searches.tolist() == [243]


def test_the_ensemble_keeps_the_proposal_all_members_agree_on_best(estimators):
    """Each member proposes its one-start posture; the one with the lowest residual summed
    over the members wins, and its tips are the first member's."""
    est = estimators["ensemble"]
    truth = sample_params(12, rng=11, placement=False)
    obs = observed_tips(truth) + np.random.default_rng(11).normal(size=(12, 4, 2))
    result = est.estimate(obs)
    flat = obs.reshape(12, 8)
    proposals = [m.complete_batch(np.c_[np.full((12, 5), np.nan), flat], n_starts=1).x[:, :5]
                 for m in est.psoms_]

    def summed(s):
        return sum(((m.value(s)[:, 5:] - flat) ** 2).sum(axis=1) for m in est.psoms_)

    best = np.min([summed(p) for p in proposals], axis=0)
    np.testing.assert_allclose(summed(result.params), best, rtol=1e-9)
    first = est.psoms_[0].value(result.params)[:, 5:]
    np.testing.assert_allclose(result.tips.reshape(12, 8), first)
    assert np.all(result.searches == 3)


def test_a_restart_threshold_of_zero_searches_every_observation_again(psom):
    obs = observed_tips(sample_params(4, rng=2, placement=False))
    est = PostureEstimator("restart", restart_residual=0.0).fit(psom).estimate(obs)
    assert np.all(est.searches == 9)
    with pytest.raises(EstimatorConfigError, match="restart_residual"):
        PostureEstimator("restart", restart_residual=-1e-9)


def test_an_ensemble_without_members_is_refused():
    with pytest.raises(EstimatorConfigError, match="at least one member"):
        PostureEstimator("ensemble", ensemble_insets=())


def test_fit_uses_the_given_psom_and_the_given_ranges():
    own = hand_posture_psom(n_starts=2, max_iter=7)
    assert own.max_iter == 7
    assert PostureEstimator().fit(own).psoms_[0] is own
    ranges = ParamRanges(pitch=(-0.2, 0.2))
    fitted = PostureEstimator(ranges=ranges).fit().psoms_[0]
    np.testing.assert_allclose(np.c_[fitted.lower_, fitted.upper_], posture_box(ranges))
    assert posture_box(ranges)[4].tolist() == [-0.2, 0.2]


def test_reprojection_error_is_the_mean_pixel_distance_over_the_four_tips():
    truth = sample_params(3, rng=4, placement=False)
    np.testing.assert_allclose(reprojection_error(truth, observed_tips(truth) + [3.0, 4.0]), 5.0)
    shifted = observed_tips(truth)
    shifted[:, 0] += [6.0, 8.0]  # one tip 10 px off, the others exact
    np.testing.assert_allclose(reprojection_error(truth, shifted), 2.5)


def test_tip_error_3d_is_the_mean_over_the_five_fingertips():
    truth = sample_params(4, rng=6, placement=False)
    off = truth.copy()
    off[:, 2] = np.clip(off[:, 2] + 0.3, 0.0, 1.0)  # the grip moves thumb and index most
    per_tip = 1e3 * np.linalg.norm(fingertips_world(off) - fingertips_world(truth), axis=-1)
    assert per_tip.shape == (4, 5) and np.all(per_tip.max(axis=1) > 1.2 * per_tip.mean(axis=1))
    np.testing.assert_allclose(tip_error_3d(off, truth), per_tip.mean(axis=1))


def test_one_hand_may_be_given_as_eight_numbers(estimators):
    tips = observed_tips(MIRROR_CASE[None])[0]
    est = estimators["single"]
    np.testing.assert_array_equal(est.estimate(tips.reshape(8)).params, est.estimate(tips).params)
