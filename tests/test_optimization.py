"""The optimization approach: real IPOPT solves on a real clip, re-checked at 1 kHz."""

from functools import cache

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from conftest import excerpt_motion, robot
from splinemotion import bspline
from splinemotion.dynamics import inverse_dynamics
from splinemotion.optimization import (
    OptimizationSettings,
    Problem,
    _contact_check,
    _held_rows,
    _recheck_samples,
    _torque_check,
    _torque_ratios,
    optimize,
    torque_structure,
)
from splinemotion.result import Result
from splinemotion.robot import load_robot
from splinemotion.verify import sample_times, torques, verify

DURATION = 1.0


@cache
def solved(torque_scale=0.5, **settings):
    r = load_robot("talos", torque_scale=torque_scale)
    motion = excerpt_motion("talos", DURATION)
    spline, report = optimize(r, motion.times, motion.angles, OptimizationSettings(**settings),
                              motion.hand_frames, motion.hand_positions)
    check = verify(Result.from_robot(r, spline, motion.times, motion.angles), 1000.0)
    return r, motion, spline, report, check


def rms(spline, motion):
    return bspline.rms_error(spline, motion.times, motion.angles)


def test_hard_limits_hold_at_1khz_with_half_torque():
    r, motion, spline, report, check = solved()
    assert report.success, report.status
    summary = check.summary()
    assert summary["worst_angle_excess"] <= 1e-6
    assert summary["worst_velocity_ratio"] <= 1.0 + 1e-6  # guaranteed mode: for all t
    assert summary["worst_torque_ratio"] <= 1.01
    assert report.holds["velocity"] == "for all t (derivative control points)"
    # tracking: within 1.3 x the best fit that only clips to the angle limits
    clipped = bspline.fit_least_squares(motion.times, np.clip(
        motion.angles, r.position_lower, r.position_upper), 20.0)
    assert rms(spline, motion) <= 1.3 * rms(clipped, motion)


def test_each_constraint_is_active():
    """Removing a constraint breaks its limit on the same clip."""
    _, _, _, _, free = solved(torque=False)
    assert free.summary()["worst_torque_ratio"] > 1.1
    r = robot("talos")
    motion = excerpt_motion("talos", DURATION)
    plain = bspline.fit_least_squares(motion.times, motion.angles, 20.0)
    raw = verify(Result.from_robot(r, plain, motion.times, motion.angles), 1000.0).summary()
    assert raw["worst_velocity_ratio"] > 1.2 and raw["worst_angle_excess"] > 0.1


def test_paper_knot_velocity_mode_overshoots_between_knots():
    """Solved tightly (the optimum presses on the bounds), knot-only velocity constraints
    leave the curve faster than the limit between the knots."""
    _, _, _, report, check = solved(velocity_mode="knots", torque=False, tolerance=1e-6)
    assert report.holds["velocity"] == "at knots (eq. 3) and mid-periods (eq. 4) only"
    assert check.summary()["worst_velocity_ratio"] > 1.0 + 1e-3


def test_hand_term_pulls_the_wrist_towards_pos():
    from splinemotion.retarget import IkSettings, _Ik  # noqa: F401  (frames by name)

    r, motion, plain, _, _ = solved(torque=False, weight=0.0)
    _, _, weighted, _, _ = solved(torque=False, weight=50.0)

    def hand_error(spline):
        import pinocchio as pin

        q = spline.evaluate(motion.times)
        errors = []
        for qi, goal in zip(q, motion.hand_positions):
            pin.framesForwardKinematics(r.model, r.data, qi)
            errors.append([np.linalg.norm(r.data.oMf[r.frame_id(f)].translation - g)
                           for f, g in zip(motion.hand_frames, goal)])
        return float(np.mean(errors))

    assert hand_error(weighted) < 0.9 * hand_error(plain)
    assert rms(weighted, motion) > rms(plain, motion)  # the trade-off of objective (13)


def test_infeasible_torque_is_reported_not_success():
    """The left arm must stay held out sideways (arm_left_2 >= 1.4 rad) with a tenth of the
    shoulder's torque: gravity alone needs more, whatever the motion."""
    r = load_robot("talos", overrides={"arm_left_2_joint": {"lower": 1.4, "effort": 0.3}})
    motion = excerpt_motion("talos", DURATION)
    spline, report = optimize(r, motion.times, motion.angles,
                              OptimizationSettings(lazy_rounds=0, max_iter=100))
    assert not report.success
    check = verify(Result.from_robot(r, spline, motion.times, motion.angles), 1000.0)
    assert not check.passed
    assert any(line.startswith("arm_left_2_joint: torque") for line in check.failures())


@pytest.mark.parametrize("name", ["romeo", "g1"])
def test_other_robots(name):
    r = load_robot(name, torque_scale=0.5)
    motion = excerpt_motion(name, DURATION)
    spline, report = optimize(r, motion.times, motion.angles, OptimizationSettings())
    assert report.success, report.status
    summary = verify(Result.from_robot(r, spline, motion.times, motion.angles),
                     1000.0).summary()
    assert summary["passed"], summary["failures"]


def probe_model(r, motion):
    """A check point placed where the reference puts the left wrist at t = 0.5 s, against
    the left hand's capsule."""
    import pinocchio as pin

    from splinemotion.collision import CheckPoint, CollisionModel, default_model

    q = np.clip(motion.angles[len(motion.times) // 2], r.position_lower, r.position_upper)
    pin.framesForwardKinematics(r.model, r.data, q)
    torso, wrist = (r.data.oMf[r.frame_id(f)] for f in ("torso_2_link", "arm_left_7_link"))
    hand = next(c for c in default_model("talos").capsules if c.name == "left_hand")
    return CollisionModel((CheckPoint("probe", "torso_2_link",
                                      tuple(torso.actInv(wrist.translation)), 0.05),),
                          (hand,), ((0, 0),))


def least_clearance(r, motion, spline, model) -> float:
    return verify(Result.from_robot(r, spline, motion.times, motion.angles,
                                    collision_model=model), 1000.0).summary()[
        "min_capsule_clearance"]


def test_collision_constraint_is_active():
    """The probe: the unconstrained solution passes through it, the constrained one keeps
    clear at 1 kHz."""
    r = load_robot("talos")
    motion = excerpt_motion("talos", DURATION)
    model = probe_model(r, motion)
    settings = dict(torque=False, lazy_rounds=6)
    free, _ = optimize(r, motion.times, motion.angles, OptimizationSettings(**settings))
    held, report = optimize(r, motion.times, motion.angles,
                            OptimizationSettings(collision=True, **settings), collision=model)
    assert report.success, report.status
    assert "collision" in report.holds
    assert least_clearance(r, motion, free, model) < -0.02
    assert least_clearance(r, motion, held, model) >= -1e-4


def test_sequential_contacts_reach_the_exact_rows_optimum():
    """The interior point with the contact rows linear and moved to each iterate
    (``sequential``) keeps the capsule model clear at 1 kHz and lands on the exact rows'
    optimum, one solve per round as with the exact rows."""
    from splinemotion.collision import default_model

    r = load_robot("talos")
    motion = excerpt_motion("talos", 2.0)
    model = default_model("talos")
    curves = {}
    for contacts in ("exact", "sequential"):
        curves[contacts], report = optimize(
            r, motion.times, motion.angles, OptimizationSettings(
                solver="interior", interior_contacts=contacts), collision=model)
        assert report.success, report.status
        assert least_clearance(r, motion, curves[contacts], model) >= 0.0
        assert all(round_["solves"] == 1 for round_ in report.rounds)
    assert rms(curves["sequential"], motion) == pytest.approx(rms(curves["exact"], motion),
                                                              rel=1e-3)


def test_torque_constraint_jacobian_matches_rnea_finite_differences():
    """The torque rows' Jacobian IPOPT gets (Pinocchio's RNEA derivatives through the
    B-spline weights) against central differences of pinocchio.rnea along the curve."""
    r = robot("talos")
    motion = excerpt_motion("talos", 0.5)
    problem = Problem(r, motion.times, motion.angles, OptimizationSettings())
    at = problem.torque_times()
    P = np.clip(problem.initial.control_points, r.position_lower, r.position_upper)
    state = [ca.DM(bspline.collocation_matrix(at, problem.start, problem.T, problem.K, d)
                   @ P).T for d in range(3)]
    jacobian = np.array(ca.evalf(problem._torque_jacobian(at, state)))

    def torques(points):  # vec(tau.T): joint-major rows
        q, v, a = (bspline.evaluate(points, problem.T, at, problem.start, d) for d in range(3))
        return np.array([pin.rnea(r.model, r.data, *s) for s in zip(q, v, a)]).T.ravel()

    rng = np.random.default_rng(0)
    h = 1e-6
    for column in rng.choice(P.size, 25, replace=False):  # x is time-major: k J + j
        step = np.zeros(P.size)
        step[column] = h
        step = step.reshape(P.shape)
        numeric = (torques(P + step) - torques(P - step)) / (2 * h)
        np.testing.assert_allclose(jacobian[:, column], numeric,
                                   atol=1e-5 * max(1.0, np.abs(numeric).max()))


@pytest.mark.parametrize("name", ["talos", "romeo", "g1"])
def test_torque_structure_is_pinocchios_derivative_pattern(name):
    """The (joint, joint) entries the torque rows keep are exactly those where Pinocchio's
    RNEA derivatives (angle, velocity or acceleration) are nonzero at random states: an
    arm's torque has no entry for the other arm's or the head's joints."""
    r = robot(name)
    structure = torque_structure(inverse_dynamics(r.model))
    rng = np.random.default_rng(3)
    seen = np.zeros_like(structure)
    for _ in range(5):
        state = [rng.uniform(r.position_lower, r.position_upper),
                 *rng.uniform(-1.0, 1.0, (2, r.n_joints))]
        partials = pin.computeRNEADerivatives(r.model, r.data, *state)
        seen |= np.any([np.abs(np.asarray(p)) > 0 for p in partials], axis=0)
    mirror = np.triu(seen) | np.triu(seen).T  # Pinocchio fills the mass matrix's upper half
    np.testing.assert_array_equal(structure, seen | mirror)
    assert structure.sum() < structure.size  # sparser than dense


def test_contact_constraint_jacobian_matches_finite_differences():
    """The contact rows IPOPT gets (a pair's CasADi clearance and its gradient in the joints
    it moves with, through the B-spline weights) against the numpy capsule model
    (``Evaluator.clearances``) and its central differences along the curve."""
    from splinemotion.collision import Evaluator, default_model

    r = robot("talos")
    model = default_model("talos")
    motion = excerpt_motion("talos", 0.5)
    problem = Problem(r, motion.times, motion.angles, OptimizationSettings(), collision=model)
    at = problem.start + problem.T * np.arange(0.0, problem.K - 3, 0.25)  # knots and between
    P = problem.clipped_start()
    evaluator = Evaluator(r, model)

    def clearances(points):
        return evaluator.clearances(bspline.evaluate(points, problem.T, at, problem.start))

    rng = np.random.default_rng(1)
    reference = clearances(P)
    q = ca.DM(bspline.collocation_matrix(at, problem.start, problem.T, problem.K) @ P).T
    for pair in rng.choice(len(model.pairs), 4, replace=False):
        function, joints = problem._clearance(int(pair))
        assert 0 < len(joints) < r.n_joints  # only the joints the pair moves with
        value, gradient = function.map(len(at))(q)
        np.testing.assert_allclose(np.array(value).ravel(), reference[:, pair], atol=1e-9)
        jacobian = np.array(ca.evalf(problem._chain(at, [gradient], 1, joints)))
        h, largest = 1e-6, 0.0
        columns = rng.integers(problem.K, size=8) * r.n_joints + rng.choice(joints, 8)
        for column in columns:  # x is time-major: k J + j
            step = np.zeros(P.size)
            step[column] = h
            step = step.reshape(P.shape)
            numeric = (clearances(P + step)[:, pair] - clearances(P - step)[:, pair]) / (2 * h)
            np.testing.assert_allclose(jacobian[:, column], numeric, atol=1e-6)
            largest = max(largest, np.abs(numeric).max())
        assert largest > 1e-3  # the columns tried move the pair


def test_warm_started_round_reaches_the_cold_solution():
    """A lazy round warm-started from the previous round's primal and dual solution (its
    rows matched by kind, time and joint; the torque points the 1 kHz check flagged added at
    zero) ends where a cold solve of the same problem ends (the same tracking error, the
    flagged overload gone), in fewer iterations."""
    r = load_robot("talos", torque_scale=0.3)  # the torque rows bind on this excerpt
    motion = excerpt_motion("talos", DURATION)
    # no margin: the peaks between the points then go over the limit
    problem = Problem(r, motion.times, motion.angles, OptimizationSettings(torque_margin=0.0,
                                                                          solver="ipopt"))
    x, _, _, duals = problem.solve(None, "objective")
    worst, problem.extra_times = _torque_check(r, bspline.Spline(x, problem.T, problem.start),
                                               1.0)
    assert worst > 1.0 and len(problem.extra_times)  # between the first round's points
    warm, warm_stats, _, _ = problem.solve(x, "objective", None, duals)
    cold, cold_stats, _, _ = problem.solve(None, "objective")
    assert warm_stats["return_status"] == cold_stats["return_status"] == "Solve_Succeeded"
    splines = [bspline.Spline(p, problem.T, problem.start) for p in (warm, cold)]
    assert rms(splines[0], motion) == pytest.approx(rms(splines[1], motion), rel=1e-2)
    assert _torque_check(r, splines[0], 1.0)[0] < worst
    assert warm_stats["iter_count"] < cold_stats["iter_count"]


def test_a_round_out_of_iterations_resumes_warm():
    """IPOPT stopped by max_iter in a round: the next round goes on from its primal and dual
    point (and what the 1 kHz check flags) instead of giving up, and reaches the optimum a
    single unbounded solve reaches."""
    r = load_robot("talos", torque_scale=0.5)
    motion = excerpt_motion("talos", DURATION)
    short, report = optimize(r, motion.times, motion.angles,
                             OptimizationSettings(hessian="objective", max_iter=8,
                                                  solver="ipopt"))
    assert report.rounds[0]["status"] == "Maximum_Iterations_Exceeded"
    assert report.success and len(report.rounds) > 1
    full, _ = optimize(r, motion.times, motion.angles, OptimizationSettings(hessian="objective",
                                                                            solver="ipopt"))
    assert rms(short, motion) == pytest.approx(rms(full, motion), rel=2e-2)


def test_an_interior_solve_out_of_iterations_is_finished_by_ipopt():
    """The interior point given 5 iterations (whole-curve solves that do not converge): the
    first round out of iterations is resumed by the next as before; that one out of
    iterations too, IPOPT finishes it from where it stopped, the round says so, and the
    result is the optimum of IPOPT alone (RMS within 1 %), within the limits at 1 kHz."""
    r = load_robot("talos", torque_scale=0.5)
    motion = excerpt_motion("talos", DURATION)
    spline, report = optimize(r, motion.times, motion.angles,
                              OptimizationSettings(solver="interior", max_iter=5))
    assert report.success, report.status
    first, second = report.rounds[:2]
    assert first["status"] == "max_iter" and not first["finished_by_ipopt"]
    assert second["finished_by_ipopt"] and second["iterations"] > 5
    ipopt, _ = optimize(r, motion.times, motion.angles, OptimizationSettings(solver="ipopt"))
    assert rms(spline, motion) == pytest.approx(rms(ipopt, motion), rel=1e-2)
    assert verify(Result.from_robot(r, spline, motion.times, motion.angles), 1000.0).passed
    _, plain = optimize(r, motion.times, motion.angles, OptimizationSettings(solver="interior"))
    assert not any(round_["finished_by_ipopt"] for round_ in plain.rounds)


def test_local_round_holds_the_rest_and_reaches_the_whole_re_solve():
    """A round after a solved one re-solves only the control points within ``lazy_reach``
    of the torque points it adds: the others stay bit-identical, the flagged overload goes,
    and the tracking error is the one re-solving the whole curve reaches."""
    r = load_robot("talos", torque_scale=0.3)  # the torque rows bind on this excerpt
    motion = excerpt_motion("talos", 3.0)
    # no margin: the peaks between the points then go over the limit
    problem = Problem(r, motion.times, motion.angles, OptimizationSettings(torque_margin=0.0,
                                                                          solver="ipopt"))
    x, _, _, duals = problem.solve(None, "objective")
    worst, flagged = _torque_check(r, bspline.Spline(x, problem.T, problem.start), 1.0)
    assert worst > 1.0 and len(flagged)
    problem.extra_times = flagged
    problem.frozen = _held_rows(problem, flagged, 3, None)
    k, _ = bspline.locate(flagged, problem.start, problem.T, problem.K - 3)
    near = np.unique((k[:, None] + np.arange(-3, 7)).clip(0, problem.K - 1))
    assert not problem.frozen[near].any() and problem.frozen.sum() == problem.K - len(near)
    local, stats, _, _ = problem.solve(x, "objective", None, duals)
    problem.frozen = None
    whole, _, _, _ = problem.solve(x, "objective", None, duals)
    assert stats["return_status"] == "Solve_Succeeded"
    held = _held_rows(problem, flagged, 3, None)
    assert np.array_equal(local[held], x[held])
    splines = [bspline.Spline(p, problem.T, problem.start) for p in (local, whole)]
    assert _torque_check(r, splines[0], 1.0)[0] < worst
    assert rms(splines[0], motion) == pytest.approx(rms(splines[1], motion), rel=1e-2)


def test_feasible_start_keeps_ipopt_near_it():
    """From the sweep filter's curve (within every limit, clear of every capsule pair) the
    small barrier parameter of ``feasible`` reaches the optimum IPOPT's default barrier
    reaches from the same start, in far fewer iterations (the default pushes the start
    away from the contacts it touches, then comes back)."""
    from splinemotion.collision import Evaluator, default_model
    from splinemotion.filtering import FilterSettings, filter_motion
    from splinemotion.optimization import _contact_check

    r = load_robot("talos")
    motion = excerpt_motion("talos", 3.0)
    model = default_model("talos")
    problem = Problem(r, motion.times, motion.angles, OptimizationSettings(), collision=model)
    clipped = bspline.Spline(problem.clipped_start(), problem.T, problem.start)
    problem.contacts, _ = _contact_check(Evaluator(r, model), clipped, 0.01)
    sweep, _ = filter_motion(motion.times, motion.angles, r, model, FilterSettings(rate=20.0))
    runs = [problem.solve(sweep.control_points, "objective", None, None, feasible=near)
            for near in (True, False)]
    assert [run[1]["return_status"] for run in runs] == ["Solve_Succeeded"] * 2
    splines = [bspline.Spline(run[0], problem.T, problem.start) for run in runs]
    assert rms(splines[0], motion) == pytest.approx(rms(splines[1], motion), rel=1e-2)
    assert 2 * runs[0][1]["iter_count"] < runs[1][1]["iter_count"]


def test_torque_margin_holds_at_the_constraint_points():
    """With ``torque_margin`` m, |tau| (``pinocchio.rnea``) stays within (1 - m) x the limit
    at the knots and mid-periods, and the bound is active there (this excerpt at half
    torque reaches 0.96 x with no margin)."""
    r, _, spline, report, _ = solved(torque_margin=0.2, lazy_rounds=0, solver="ipopt")
    assert report.success, report.status
    assert "within 0.8 x the limit" in report.holds["torque"]
    segments = len(spline.control_points) - 3
    at = spline.start_time + spline.knot_period * np.arange(0.0, segments + 0.25, 0.5)
    tau = torques(r.model, *(spline.evaluate(at, d) for d in range(3)))
    worst = (np.abs(tau) / r.torque_limit).max()
    assert 0.79 < worst <= 0.8 + 1e-4


def test_contact_check_takes_the_pairs_nearer_than_the_lookahead():
    """Every capsule pair nearer than ``within`` somewhere at 1 kHz, and only those, gets
    constraint times, one within an eighth of a period of each such sample; a look-ahead of
    2 cm takes more pairs than the contacts alone."""
    from splinemotion.collision import Evaluator, default_model

    r = load_robot("talos")
    motion = excerpt_motion("talos", DURATION)
    spline = bspline.fit_least_squares(motion.times, np.clip(
        motion.angles, r.position_lower, r.position_upper), 20.0)
    evaluator = Evaluator(r, default_model("talos"))
    at = sample_times(spline, 1000.0)
    clear = evaluator.clearances(spline.evaluate(at))
    found = {}
    for within in (0.0, 0.02):
        found[within] = _contact_check(evaluator, spline, np.inf, within)[0]
        near = clear < within
        assert sorted(found[within]) == np.flatnonzero(near.any(axis=0)).tolist()
        for pair, times in found[within].items():
            gap = np.abs(at[near[:, pair], None] - times[None, :]).min(axis=1)
            assert gap.max() <= spline.knot_period / 8 + 1e-9
    assert len(found[0.02]) > len(found[0.0]) > 0


def test_interior_and_ipopt_reach_the_same_optimum():
    """The same problem (one round: the torque points fixed) solved by both backends to a
    tight tolerance: the same objective, within the limits at the constraint points."""
    from splinemotion.trajectory_windows import TrajectoryWindows

    r = load_robot("talos", torque_scale=0.5)
    motion = excerpt_motion("talos", DURATION)
    objectives = {}
    for solver, tight in (("ipopt", dict(tolerance=1e-9, hessian="exact")),
                          ("interior", dict(interior_tolerance=1e-7,
                                            interior_acceptable=0.0))):
        settings = OptimizationSettings(solver=solver, lazy_rounds=0, **tight)
        spline, report = optimize(r, motion.times, motion.angles, settings)
        assert report.rounds[0]["status"] in ("Solve_Succeeded", "solved"), report.status
        problem = Problem(r, motion.times, motion.angles, settings)
        nlp = TrajectoryWindows(problem, spline.control_points, None)
        objectives[solver] = nlp.objective(spline.control_points, False)[0]
        _, torque, hold = nlp.evaluate(spline.control_points, False).rows
        for rows in (torque, hold):  # (hold: the first posture's gravity torque)
            assert np.abs(rows.value).max() <= (1 - settings.torque_margin) * (1 + 1e-4)
    assert objectives["interior"] == pytest.approx(objectives["ipopt"], rel=1e-4)


def test_interior_backend_passes_the_verifier():
    r, motion, spline, report, check = solved(solver="interior")
    assert report.success, report.status
    summary = check.summary()
    assert summary["worst_angle_excess"] <= 1e-6
    assert summary["worst_velocity_ratio"] <= 1.0 + 1e-6
    assert summary["worst_torque_ratio"] <= 1.01
    assert report.rounds[0]["linear_algebra_s"] > 0  # the banded solver ran


def test_contact_check_reports_the_deepest_contact_share():
    """The share of its pair's critical distance the deepest 1 kHz contact is inside (what
    sends the interior point back to the sweep's curve), against the dense clearances."""
    from splinemotion.collision import Evaluator, default_model

    r = load_robot("talos")
    motion = excerpt_motion("talos", 1.0)
    evaluator = Evaluator(r, default_model("talos"))
    problem = Problem(r, motion.times, motion.angles, OptimizationSettings())
    spline = bspline.Spline(problem.clipped_start(), problem.T, problem.start)
    contacts, depth = _contact_check(evaluator, spline, 0.01)
    clear = evaluator.clearances(spline.evaluate(sample_times(spline, 1000.0)))
    assert contacts and clear.min() < 0.0  # the clipped reference collides
    assert depth == pytest.approx(float((-clear / evaluator.critical).max()), rel=1e-12)


@pytest.mark.parametrize("constraints, message", [
    (dict(torque_times=np.array([np.nan])), "constraints.torque_times"),
    (dict(torque_times=np.array([99.0])), "within the curve"),
    (dict(contacts={99999: np.array([0.1])}), "pair 99999"),
    (dict(contacts={3: np.array([np.inf])}), "constraints.contacts[3]")])
def test_constraints_from_elsewhere_are_checked_before_solving(constraints, message):
    from splinemotion.collision import default_model
    from splinemotion.errors import UserError
    from splinemotion.optimization import ConstraintPoints

    r = load_robot("talos")
    motion = excerpt_motion("talos", 0.5)
    with pytest.raises(UserError, match=message.replace("[", r"\[").replace("]", r"\]")):
        optimize(r, motion.times, motion.angles, OptimizationSettings(),
                 collision=default_model("talos"), constraints=ConstraintPoints(**constraints))


@cache
def two_rounds():
    """1 kHz re-checks after a first round: the first 2 s of CMU 05_10's raw angles, real
    limits, capsules (contacts found after the first round)."""
    from splinemotion.collision import default_model

    r = load_robot("talos")
    motion = excerpt_motion("talos", 2.0, clip="cmu_05_10")
    model = default_model("talos")
    settings = OptimizationSettings(solver="interior")
    spline, report = optimize(r, motion.times, motion.angles, settings, collision=model)
    return r, motion, model, settings, spline, report


def test_a_recheck_measures_again_where_the_curve_moved_and_where_the_last_found():
    """After a local round the 1 kHz re-check measures the segments one of whose 4 control
    points moved and those of the last check's findings; what it measures there is what a
    full check measures."""
    from splinemotion.collision import Evaluator

    r, motion, model, _, clean, _ = two_rounds()
    x = clean.control_points
    seen = x.copy()
    seen[10, 3] += 0.1  # control point 10 moved: segments 7..10
    start, period = clean.start_time, clean.knot_period
    found = np.array([start + 20.4 * period])  # a finding in segment 20
    again = _recheck_samples(clean, x, seen, found)
    at = sample_times(clean, 1000.0)
    segment = np.minimum(np.floor((at - start) / period).astype(int), len(x) - 4)
    np.testing.assert_array_equal(again, np.isin(segment, [7, 8, 9, 10, 20]))
    # torque: measured where asked, the rest taken from the last check
    full = _torque_ratios(r, clean)
    stale = np.where(again, -1.0, full)
    np.testing.assert_array_equal(_torque_ratios(r, clean, again, stale), full)
    # contacts: the clean result with control points 10..13 from the colliding clipped
    # reference; the re-check over the segments they touch returns a full check's rows
    problem = Problem(r, motion.times, motion.angles, OptimizationSettings())
    colliding = x.copy()
    colliding[10:14] = problem.clipped_start()[10:14]
    spline = bspline.Spline(colliding, period, start)
    evaluator = Evaluator(r, model)
    contacts, depth = _contact_check(evaluator, spline, 0.01)
    assert contacts and depth > 0
    where = _recheck_samples(spline, colliding, x, np.zeros(0))
    assert 0 < where.sum() < len(where)
    partial, partial_depth = _contact_check(evaluator, spline, 0.01, only=where)
    assert partial.keys() == contacts.keys()
    for pair in contacts:
        np.testing.assert_array_equal(partial[pair], contacts[pair])
    assert partial_depth == depth


def test_the_last_rounds_check_is_the_full_checks():
    """The rounds' partial re-checks add up to a full one: the final round's worst torque
    ratio and contacts are those of a full 1 kHz check of the result."""
    from splinemotion.collision import Evaluator

    r, motion, model, settings, spline, report = two_rounds()
    assert report.success, report.status
    assert len(report.rounds) > 1  # the later rounds checked part of the curve
    last = report.rounds[-1]
    assert last["worst_torque_ratio_1kHz"] == _torque_check(r, spline,
                                                            settings.lazy_tolerance)[0]
    contacts, _ = _contact_check(Evaluator(r, model), spline, settings.contact_band)
    assert last["contacts_found_1kHz"] == sum(len(t) for t in contacts.values()) == 0


@pytest.mark.parametrize("reach", [2, 30])
def test_a_local_round_freeing_most_of_the_curve_re_solves_all_of_it(reach):
    """A lazy round re-solves only the control points within ``lazy_reach`` of what it
    adds, unless that frees more than LOCAL_SHARE of the curve (the interior point's local
    re-solves are capped): then the whole curve, uncapped."""
    from splinemotion.collision import default_model
    from splinemotion.optimization import LOCAL_SHARE

    r = load_robot("talos", torque_scale=0.5)
    motion = excerpt_motion("talos", 2.0, clip="cmu_05_03")  # raw: the same at any torque
    _, report = optimize(r, motion.times, motion.angles,
                         OptimizationSettings(solver="interior", lazy_reach=reach),
                         collision=default_model("talos"))
    assert report.success, report.status
    K = report.rounds[0]["free_control_points"]
    later = [round_["free_control_points"] for round_ in report.rounds[1:]]
    assert later and all(free == K or free <= LOCAL_SHARE * K for free in later), later
    if reach == 2:
        assert min(later) < K  # a local round
    else:
        assert later == [K] * len(later)
