"""The optimization problem as windows: values against pinocchio.rnea, the numpy capsule
model and forward kinematics, Jacobians against central differences."""

import numpy as np
import pinocchio as pin

from conftest import excerpt_motion, robot
from splinemotion import bspline
from splinemotion.collision import Evaluator, default_model
from splinemotion.optimization import OptimizationSettings, Problem
from splinemotion.robot import load_robot
from splinemotion.trajectory_windows import CLEARANCE_UNIT, LinearRows, TrajectoryWindows
from splinemotion.verify import torques


def windows_problem(**settings):
    r = robot("talos")
    motion = excerpt_motion("talos", 0.5)
    model = default_model("talos")
    problem = Problem(r, motion.times, motion.angles, OptimizationSettings(**settings),
                      motion.hand_frames, motion.hand_positions, collision=model)
    P = problem.clipped_start()
    knots = problem.start + problem.T * np.arange(problem.K - 3)
    problem.contacts = {3: knots[::2], 40: knots[1::3] + 0.3 * problem.T}
    return r, motion, problem, P, TrajectoryWindows(problem, P, Evaluator(r, model))


def central_difference(function, P, column, h=1e-6):
    step = np.zeros(P.size)
    step[column] = h
    step = step.reshape(P.shape)
    return (function(P + step) - function(P - step)) / (2 * h)


def test_rows_match_the_oracles():
    r, motion, problem, P, nlp = windows_problem()
    velocity, torque, hold, contacts = nlp.evaluate(P, True).rows
    np.testing.assert_allclose(velocity.value, np.diff(P, axis=0) / problem.T
                               / r.velocity_limit, atol=1e-12)
    at = problem.torque_times()
    spline = bspline.Spline(P, problem.T, problem.start)
    tau = torques(r.model, *(spline.evaluate(at, d) for d in range(3)))
    np.testing.assert_allclose(torque.value, tau / r.torque_limit, atol=1e-9)
    first = spline.evaluate(np.array([problem.start]))[0]  # held at rest before the start
    np.testing.assert_allclose(hold.value[0], pin.computeGeneralizedGravity(
        r.model, r.model.createData(), first) / r.torque_limit, atol=1e-9)
    evaluator = Evaluator(r, default_model("talos"))
    first = 0  # the contact rows: pair by pair, in the problem's order
    for pair, times in problem.contacts.items():
        clear = evaluator.clearances(spline.evaluate(times))[:, pair]
        np.testing.assert_allclose(contacts.value[first : first + len(times), 0],
                                   clear / CLEARANCE_UNIT, atol=1e-9)
        first += len(times)
    assert first == len(contacts.value)


def test_jacobians_match_central_differences():
    r, motion, problem, P, nlp = windows_problem(weight=2.0)
    evaluation = nlp.evaluate(P, True)
    rng = np.random.default_rng(0)
    for group, windows in enumerate(evaluation.rows):
        dense = np.zeros((windows.value.size, P.size))
        for column in range(P.size):
            unit = np.zeros(P.shape)
            unit.ravel()[column] = 1.0
            dense[:, column] = windows.apply(unit).ravel()
        for column in rng.choice(P.size, 12, replace=False):
            numeric = central_difference(lambda Q, g=group: nlp.evaluate(Q, False).rows[g]
                                         .value.ravel(), P, column)
            np.testing.assert_allclose(dense[:, column], numeric, atol=1e-5, rtol=1e-5)
    # the objective's gradient (tracking and the hand term)
    for column in rng.choice(P.size, 12, replace=False):
        numeric = central_difference(lambda Q: np.array([nlp.objective(Q, False)[0]]), P,
                                     column)
        np.testing.assert_allclose(evaluation.gradient.ravel()[column], numeric[0],
                                   rtol=1e-5, atol=1e-7)


def test_tracking_hessian_is_the_exact_one():
    r, motion, problem, P, _ = windows_problem(weight=0.0)  # objective (12) alone
    nlp = TrajectoryWindows(problem, P, None)
    hessian = nlp.objective(P, True)[2].dense()
    B = nlp.collocation.toarray()
    expected = np.kron(B.T @ B, np.eye(problem.J)) * 2.0 * nlp.scale / len(problem.times)
    np.testing.assert_allclose(hessian, expected, atol=1e-10)


def test_hand_term_is_forward_kinematics():
    r, motion, problem, P, nlp = windows_problem(weight=3.0)
    tracking = TrajectoryWindows(problem, P, None)
    tracking.hand = None
    stride = problem.settings.hand_stride
    at = problem.times[::stride]
    q = bspline.evaluate(P, problem.T, at, problem.start)
    error = 0.0
    for qi, goal in zip(q, motion.hand_positions[::stride]):
        pin.framesForwardKinematics(r.model, r.data, qi)
        for h, frame in enumerate(motion.hand_frames):
            error += float(np.sum((r.data.oMf[r.frame_id(frame)].translation - goal[h]) ** 2))
    expected = tracking.objective(P, False)[0] + nlp.scale * 3.0 * error / len(at)
    assert np.isclose(nlp.objective(P, False)[0], expected, rtol=1e-12)
    assert nlp.objective(P, False)[0] > tracking.objective(P, False)[0] + 1e-3


def test_held_control_points_leave_the_objective_and_its_free_gradient_unchanged():
    """A re-solve with most control points held evaluates the hand term only where a free
    point moves the posture; the held samples' share is a constant: the objective, and its
    gradient on the free points, equal the whole problem's at the same curve."""
    r, motion, problem, P, nlp = windows_problem(weight=3.0)
    rng = np.random.default_rng(7)
    x = P + rng.normal(scale=0.05, size=P.shape)
    problem.frozen = np.ones(problem.K, bool)
    problem.frozen[4:7] = False
    local = TrajectoryWindows(problem, x, None)
    assert len(local.hand.points.first) < len(nlp.hand.points.first) and local.held_hands > 0
    whole, gradient, _ = nlp.objective(x, True)
    value, free_gradient, _ = local.objective(x, True)
    assert np.isclose(value, whole, rtol=1e-12)
    np.testing.assert_allclose(free_gradient[4:7], gradient[4:7], rtol=1e-10, atol=1e-12)


def test_hand_term_jacobian_is_pinocchios_frame_jacobian():
    r, motion, problem, P, nlp = windows_problem(weight=3.0)
    rng = np.random.default_rng(4)
    q = rng.uniform(r.position_lower, r.position_upper, size=(30, r.n_joints))
    goal = rng.normal(size=(30, len(motion.hand_frames), 3))
    term = nlp.hand
    term.goal = goal
    error, jacobian = term.errors(q, True)
    for i, qi in enumerate(q):
        pin.computeJointJacobians(r.model, r.data, qi)
        for h, frame in enumerate(motion.hand_frames):
            placed = pin.updateFramePlacement(r.model, r.data, r.frame_id(frame))
            np.testing.assert_allclose(error[i, h], placed.translation - goal[i, h],
                                       atol=1e-12)
            np.testing.assert_allclose(jacobian[i, 3 * h : 3 * h + 3], pin.getFrameJacobian(
                r.model, r.data, r.frame_id(frame), pin.LOCAL_WORLD_ALIGNED)[:3], atol=1e-12)


def test_rows_on_held_control_points_alone_are_left_out():
    """A local re-solve holds most control points: a row none of the free ones moves is a
    constant (IPOPT's build leaves it out too) and must not be a row of the problem."""
    r, motion, problem, P, _ = windows_problem()
    problem.frozen = np.ones(problem.K, bool)
    problem.frozen[8:12] = False  # control points 8..11 free
    nlp = TrajectoryWindows(problem, P, Evaluator(r, default_model("talos")))
    evaluation = nlp.evaluate(P, True)
    for windows in evaluation.rows:
        assert len(windows.first)
        touched = windows.first[:, None] + np.arange(4)
        assert (~problem.frozen[touched]).any(axis=1).all()
    velocity = evaluation.rows[0]  # p[k+1] - p[k] for k = 7..11: the steps a free point makes
    np.testing.assert_array_equal(nlp.groups[0].at, np.arange(7, 12))
    assert (nlp.lower[problem.frozen] == nlp.upper[problem.frozen]).all()
    assert velocity.value.shape == (5, r.n_joints)


def test_linear_contacts_are_the_exact_rows_to_first_order():
    """``interior_contacts: sequential``: the contact rows linearized at the start equal the
    exact ones there, change by their Jacobian elsewhere, and the exact deficit is measured
    on the true clearances."""
    r, motion, problem, P, exact = windows_problem()
    linear = TrajectoryWindows(problem, P, Evaluator(r, default_model("talos")),
                               linear_contacts=True)
    at_start = exact.evaluate(P, True).rows[3]
    np.testing.assert_allclose(linear.evaluate(P, False).rows[3].value, at_start.value,
                               atol=1e-12)
    step = np.random.default_rng(1).normal(scale=1e-2, size=P.shape)
    moved = linear.evaluate(P + step, True).rows[3]
    np.testing.assert_allclose(moved.value, at_start.value + at_start.apply(step), atol=1e-12)
    true = exact.evaluate(P + step, False).rows[3].value
    assert np.abs(true - moved.value).max() > 1e-6  # the curvature the linear rows leave out
    deficit = max(0.0, float((linear.groups[3].bounds[0] - true).max()))
    assert linear.relinearize(P + step) == deficit
    np.testing.assert_allclose(linear.evaluate(P + step, False).rows[3].value, true,
                               atol=1e-12)  # now linearized there


def test_acceleration_rows_are_the_second_derivative_control_points():
    r = load_robot("talos", acceleration=6.0)
    motion = excerpt_motion("talos", 0.5)
    problem = Problem(r, motion.times, motion.angles, OptimizationSettings())
    P = problem.clipped_start()
    nlp = TrajectoryWindows(problem, P, None)
    assert all(isinstance(group, LinearRows) for group in nlp.groups[:2])
    rows = nlp.evaluate(P, True).rows[1]
    spline = bspline.Spline(P, problem.T, problem.start)
    knots = problem.start + problem.T * np.arange(problem.K - 2)
    np.testing.assert_allclose(rows.value, spline.evaluate(knots, 2) / 6.0, atol=1e-9)
