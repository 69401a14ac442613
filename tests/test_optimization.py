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
    _torque_check,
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

    r, motion, plain, _, _ = solved(torque=False)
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
    """The interior point with the contact rows linearized and re-solved (``sequential``)
    re-linearizes where its solution left a true clearance short, keeps the capsule model
    clear at 1 kHz and lands on the exact rows' optimum."""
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
        solves = max(round_["solves"] for round_ in report.rounds)
        assert solves == 1 if contacts == "exact" else solves >= 2
    assert rms(curves["sequential"], motion) == pytest.approx(rms(curves["exact"], motion),
                                                              rel=1e-3)
