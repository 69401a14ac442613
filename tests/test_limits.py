"""Each limit's filter form on small hand-built curves whose answer is known, and on a clip."""

import numpy as np
import pinocchio as pin
import pytest
from scipy.interpolate import BSpline

from conftest import robot
from splinemotion import bspline
from splinemotion.collision import CheckPoint, CollisionModel, default_model
from splinemotion.limits import AngleLimit, CollisionLimit, TorqueLimit, VelocityLimit

T = 0.05


def test_angle_clamp_holds_for_all_t():
    angle = AngleLimit(np.array([-1.0]), np.array([1.0]))
    p = np.array([[0.0], [1.5], [2.0], [-3.0], [0.2], [0.1]])
    for k in range(len(p) - 2):
        angle.filter_knot(p, k)
    dense = bspline.evaluate(p, T, np.linspace(0, 3 * T, 1001))
    assert np.all(np.abs(dense) <= 1.0 + 1e-12)
    assert angle.excess(p).max() <= 0


def flat_then_jump(height=1.0, n=12):
    p = np.zeros((n, 1))
    p[6:] = height
    return p


def test_velocity_eq3_sets_the_knot_velocity_to_the_limit():
    limit = np.array([2.0])
    velocity = VelocityLimit(limit, T, AngleLimit(np.array([-10.0]), np.array([10.0])),
                             check="mid")
    p = flat_then_jump()
    k = 4  # knot 4 uses p4, p5, p6: (p6 - p4) / 2T = 10 rad/s
    before = p.copy()
    velocity.filter_knot(p, k, fraction=1.0)
    assert bspline.knot_velocities(p, T)[k, 0] == pytest.approx(2.0, abs=1e-12)
    # eq. (3) altered p2 = p6, then eq. (4) (the middle of segment 3) altered p1 = p5
    assert p[6, 0] == pytest.approx(before[4, 0] + 2 * T * 2.0)
    assert p[[0, 1, 2, 3, 4], 0] == pytest.approx(before[[0, 1, 2, 3, 4], 0])


def scipy_velocity(p: np.ndarray, t: float) -> float:
    """The first derivative of the uniform cubic B-spline (segment k on [kT, (k+1)T], control
    points k..k+3) at ``t``, by scipy (the oracle)."""
    knots = T * (np.arange(len(p) + 4) - 3.0)
    return float(BSpline(knots, p[:, 0], 3).derivative()(t))


def test_velocity_soft_limit_removes_half_per_pass():
    """Eqs. (9)-(10): x = 0.5 leaves half the excess after each pass on an isolated knot."""
    limit = np.array([1.0])
    velocity = VelocityLimit(limit, T, AngleLimit(np.array([-10.0]), np.array([10.0])),
                             check="mid")
    p = np.zeros((8, 1))
    p[4] = 3 * 2 * T  # the knot at t = 2T: 3 rad/s, excess 2 rad/s
    excess = []
    for _ in range(4):
        excess.append(abs(scipy_velocity(p, 2 * T)) - 1.0)
        velocity.filter_knot(p, 2, fraction=0.5)
    assert excess == pytest.approx([2.0, 1.0, 0.5, 0.25], abs=1e-12)


def test_velocity_peak_check_holds_between_knots():
    rng = np.random.default_rng(3)
    p = np.cumsum(rng.normal(0, 0.2, (40, 3)), axis=0)
    limit = np.array([1.0, 2.0, 0.5])
    velocity = VelocityLimit(limit, T, AngleLimit(np.full(3, -50.0), np.full(3, 50.0)))
    for n in range(60):
        view = p if n % 2 == 0 else p[::-1]
        for k in range(len(p) - 2):
            velocity.filter_knot(view, k, 0.5)
    spline = bspline.Spline(p, T)
    dense = spline.evaluate(np.linspace(0, spline.end_time, 20001), 1)
    assert np.all(np.abs(dense).max(axis=0) <= limit * 1.001)
    assert velocity.excess(p).max() <= 1e-3 * limit.max()


def test_torque_filter_solves_eq8_with_the_held_model():
    r = robot("talos")
    torque = TorqueLimit(r, T, AngleLimit(r.position_lower, r.position_upper))
    j = r.joint_names.index("arm_left_4_joint")
    p = np.tile(np.clip(np.zeros(r.n_joints), r.position_lower, r.position_upper) + 0.1 *
                (r.position_upper > 0.1), (8, 1))
    p[:, j] = -1.0
    p[4, j] = -1.0 + 0.2  # a sharp bump: |qdd| = 0.2 / T^2 at knot 3
    torque.hold(p)
    tau = torque.torques(p)
    k = 3
    assert abs(tau[k, j]) > r.torque_limit[j]
    before = p.copy()
    torque.filter_knot(p, k, fraction=1.0)
    after = torque.torques(p)  # same held M, h: eq. (8) solved exactly for that joint
    assert abs(after[k, j]) <= r.torque_limit[j] + 1e-9
    assert np.flatnonzero(np.abs(p - before).max(axis=1)) == [k + 1]  # only p1 moved
    for _ in range(30):  # soft passes with M, C, G re-evaluated: every joint converges
        torque.hold(p)
        torque.filter_knot(p, k, fraction=0.5)
    q, v, a = (f(p) for f in (bspline.knot_angles, lambda x: bspline.knot_velocities(x, T),
                              lambda x: bspline.knot_accelerations(x, T)))
    true = pin.rnea(r.model, r.model.createData(), q[k], v[k], a[k])
    assert np.all(np.abs(true) <= 1.001 * r.torque_limit)


def test_posture_filter_brings_gravity_within_the_margin():
    r = robot("talos")
    half = r.torque_limit * 0.5
    torque = TorqueLimit(r, T, AngleLimit(r.position_lower, r.position_upper))
    torque.robot = r
    posture = np.clip(np.zeros(r.n_joints), r.position_lower, r.position_upper)
    posture[r.joint_names.index("arm_left_2_joint")] = 1.57  # arm held out sideways
    p = np.tile(posture, (30, 1))
    original = r.torque_limit
    try:
        r.torque_limit = half
        assert torque.filter_posture(p) > 0
        for _ in range(3):
            torque.filter_posture(p)
        gravity = np.array([pin.computeGeneralizedGravity(r.model, r.data, q)
                            for q in bspline.knot_angles(p)])
        assert np.all(np.abs(gravity) <= 0.9 * half + 1e-6)
        steps = np.abs(np.diff(bspline.knot_angles(p), axis=0))
        assert np.all(steps <= 0.5 * r.velocity_limit * T + 1e-9)  # a slow shift
    finally:
        r.torque_limit = original


def test_collision_filter_clears_a_hand_from_the_chest():
    """One check point in front of Talos' chest, the left hand's capsule, the arm bent so the
    hand sits in it: the filter moves the centre control point only, and clears the pair."""
    r = robot("talos")
    hand = next(c for c in default_model("talos").capsules if c.name == "left_hand")
    q = np.clip(np.zeros(r.n_joints), r.position_lower, r.position_upper)
    for joint, value in (("arm_left_1_joint", -0.3), ("arm_left_2_joint", 0.4),
                         ("arm_left_3_joint", -1.2), ("arm_left_4_joint", -1.9)):
        q[r.joint_names.index(joint)] = value
    pin.framesForwardKinematics(r.model, r.data, q)
    torso, wrist = (r.data.oMf[r.frame_id(f)] for f in ("torso_2_link", "arm_left_7_link"))
    point = torso.actInv(wrist.translation)  # the chest point right at the wrist
    model = CollisionModel((CheckPoint("chest", "torso_2_link", tuple(point), 0.08),),
                           (hand,), ((0, 0),))
    limit = CollisionLimit(r, model, T, AngleLimit(r.position_lower, r.position_upper))
    p = np.tile(q, (6, 1))
    at = np.array([1.0])
    before = limit.clearances(p, at)[0, 0]
    assert before < -0.02
    assert limit.filter_sample(p, 1.0)
    assert 0 <= limit.clearances(p, at)[0, 0] < 0.01  # just cleared: the least change
    assert np.abs(p[[0, 1, 3, 4, 5]] - q).max() == 0  # only the control point weighing most
    moved = r.joint_names[int(np.abs(p[2] - q).argmax())]
    assert moved.startswith("arm_left_") or moved.startswith("torso_")


def test_every_limit_declares_the_protocol_and_where_it_holds():
    """Each limit is a ``Limit`` (name, holds, excess, online, linearized) and says where
    it holds: for all t, or at the points it checks."""
    from splinemotion.collision import default_model
    from splinemotion.limits import Limit

    r = robot("talos")
    angle = AngleLimit(r.position_lower, r.position_upper)
    limits = [angle, VelocityLimit(r.velocity_limit, 0.05, angle),
              VelocityLimit(r.velocity_limit, 0.05, angle, "hull"),
              TorqueLimit(r, 0.05, angle), CollisionLimit(r, default_model("talos"), 0.05, angle)]
    for limit in limits:
        assert isinstance(limit, Limit), limit.name
        assert limit.holds.startswith(("for all t", "at ")), (limit.name, limit.holds)
    assert [limit.name for limit in limits] == ["angle", "velocity", "velocity", "torque",
                                                 "collision"]
