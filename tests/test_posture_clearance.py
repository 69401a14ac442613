"""One-posture clearances against the many-posture Evaluator (the oracle for the values) and
central finite differences of it (for the gradients); the broad phase against the full
evaluation of every pair."""

import numpy as np
import pinocchio as pin
import pytest

from conftest import robot
from splinemotion.collision import Evaluator, default_model
from splinemotion.posture_clearance import BroadPhase, PostureClearance
from splinemotion.robot import BUILT_IN_ROBOTS


def random_postures(r, count, seed):
    rng = np.random.default_rng(seed)
    return rng.uniform(r.position_lower, r.position_upper, (count, r.n_joints))


@pytest.mark.parametrize("name", BUILT_IN_ROBOTS)
def test_clearances_match_the_evaluator_at_every_pair(name):
    r = robot(name)
    evaluator = Evaluator(r, default_model(name))
    clearance = PostureClearance(evaluator)
    every = np.arange(len(evaluator.pair_point))
    for q in random_postures(r, 5, 0):
        np.testing.assert_allclose(clearance.clearances(clearance.frames(q=q), every),
                                   evaluator.clearances(q)[0], atol=1e-12)


@pytest.mark.parametrize("name", BUILT_IN_ROBOTS)
def test_gradients_match_finite_differences(name):
    """Central differences of the Evaluator's clearances (step 1e-6 rad): the analytic
    gradient of every pair within 0.5 m, at postures where the pair's closest point does not
    switch ends within the step."""
    r = robot(name)
    evaluator = Evaluator(r, default_model(name))
    clearance = PostureClearance(evaluator)
    step = 1e-6
    for q in random_postures(r, 3, 1):
        pairs = np.flatnonzero(evaluator.clearances(q)[0] < 0.5)
        values, gradient = clearance.gradients(clearance.frames(q=q, jacobians=True), pairs)
        np.testing.assert_allclose(values, evaluator.clearances(q, pairs)[0], atol=1e-12)
        shifted = q + step * np.eye(r.n_joints)
        numeric = (evaluator.clearances(shifted, pairs)
                   - evaluator.clearances(q - step * np.eye(r.n_joints), pairs)) / (2 * step)
        assert np.abs(gradient - numeric.T).max() < 1e-5
        assert np.abs(gradient).max() > 0.1  # the pairs do move


def test_frames_read_from_data_placed_elsewhere():
    """Placed from another Pinocchio data already at the posture, or here: the same."""
    r = robot("talos")
    evaluator = Evaluator(r, default_model("talos"))
    clearance = PostureClearance(evaluator)
    q = random_postures(r, 1, 2)[0]
    data = r.model.createData()
    pin.computeJointJacobians(r.model, data, q)
    pin.updateFramePlacements(r.model, data)
    every = np.arange(len(evaluator.pair_point))
    here, there = clearance.frames(q=q, jacobians=True), clearance.frames(data, jacobians=True)
    np.testing.assert_array_equal(clearance.clearances(here, every),
                                  clearance.clearances(there, every))
    np.testing.assert_array_equal(here.jacobian, there.jacobian)


@pytest.mark.parametrize("name", BUILT_IN_ROBOTS)
def test_broad_phase_never_misses_a_near_pair(name):
    """Oracle: the full evaluation of every pair. Along a random walk the candidates always
    hold every pair nearer than the activation distance (and those a step could bring
    there)."""
    r = robot(name)
    evaluator = Evaluator(r, default_model(name))
    broad = BroadPhase(PostureClearance(evaluator), 0.05)
    rng = np.random.default_rng(2)
    q = np.clip(np.zeros(r.n_joints), r.position_lower, r.position_upper)
    reach = np.full(r.n_joints, 0.03)
    refreshed = 0
    for _ in range(200):
        q = np.clip(q + rng.normal(0, 0.01, r.n_joints), r.position_lower, r.position_upper)
        truth = np.flatnonzero(evaluator.clearances(q)[0] < 0.05)
        reference = broad.reference
        assert set(truth) <= set(broad.candidates(q))
        refreshed += broad.reference is not reference
        ahead = np.flatnonzero(evaluator.clearances(q)[0] - evaluator.pair_lever @ reach
                               < 0.05)
        assert set(ahead) <= set(broad.candidates(q, reach))
    assert 1 < refreshed < 200  # both branches ran: re-measured, and bounded from before


@pytest.mark.parametrize("name", BUILT_IN_ROBOTS)
def test_group_bounds_never_exceed_a_clearance(name):
    """Each pair's point-group bound is at most its exact clearance, and not vacuous: it
    rules out most pairs beyond 10 cm at some posture."""
    r = robot(name)
    evaluator = Evaluator(r, default_model(name))
    clearance = PostureClearance(evaluator)
    for q in random_postures(r, 5, 3):
        frames = clearance.frames(q=q)
        bound = clearance.lower_bounds(frames)
        exact = evaluator.clearances(q)[0]
        assert (bound <= exact + 1e-12).all()
        assert (bound > 0.1).sum() > 0.5 * (exact > 0.2).sum()
