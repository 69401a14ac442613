"""The verifier against curves whose angle, velocity and torque are known in closed form."""

import json

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import excerpt_motion, robot
from splinemotion import bspline
from splinemotion.bspline import Spline
from splinemotion.dynamics import frame_placements
from splinemotion.errors import UserError
from splinemotion.mesh_check import collision_model
from splinemotion.result import Result
from splinemotion.verify import Tolerances, hand_errors, verify


def constant_result(name, posture, duration=1.0, knot_period=0.1):
    r = robot(name)
    k = int(round(duration / knot_period)) + 3
    spline = Spline(np.tile(posture, (k, 1)), knot_period)
    t = np.linspace(0, spline.end_time, 11)
    return Result.from_robot(r, spline, t, spline.evaluate(t))


def safe_posture(name):
    """Arms abducted away from the body, everything else mid-range."""
    r = robot(name)
    q = np.clip(np.zeros(r.n_joints), r.position_lower, r.position_upper)
    for arm, sign in zip(r.spec.arms, (1, -1)):
        abduct = {"talos": f"arm_{arm.side}_2_joint", "g1": f"{arm.side}_shoulder_roll_joint",
                  "romeo": None}[name]
        if abduct:
            q[r.joint_names.index(abduct)] = sign * 0.6
    return q


def test_static_posture_torque_is_gravity():
    r = robot("talos")
    q = safe_posture("talos")
    check = verify(constant_result("talos", q))
    gravity = pin.computeGeneralizedGravity(r.model, r.model.createData(), q)
    for j, joint in enumerate(check.joints):
        assert joint.velocity_ratio == pytest.approx(0.0, abs=1e-12)
        assert joint.torque_ratio == pytest.approx(abs(gravity[j]) / r.torque_limit[j],
                                                   rel=1e-9, abs=1e-12)
        assert joint.angle_excess <= 0
    assert check.passed and check.samples == 1001


def test_linear_motion_velocity_is_exact_and_fails_above_limit():
    r = robot("talos")
    j = r.joint_names.index("head_2_joint")
    speed = 1.5 * r.velocity_limit[j]
    period = 0.05
    p = np.tile(safe_posture("talos"), (23, 1))
    p[:, j] = -0.5 + speed * period * (np.arange(23) - 1)  # a B-spline reproduces lines
    spline = Spline(p, period)
    t = np.linspace(0, spline.end_time, 5)
    result = Result.from_robot(r, spline, t, spline.evaluate(t))
    check = verify(result, rate=200)
    assert check.joints[j].velocity_ratio == pytest.approx(1.5, rel=1e-9)
    assert not check.passed
    assert any("head_2_joint: velocity 1.500 x limit" in f for f in check.failures())
    # (the torque with the armature, against a closed form: test_dynamics.py's pendulum)


def test_angle_excess_and_tolerance():
    r = robot("g1")
    q = safe_posture("g1")
    j = r.joint_names.index("left_elbow_joint")
    q[j] = r.position_upper[j] + 0.01
    result = constant_result("g1", q)
    check = verify(result, rate=100)
    assert check.joints[j].angle_excess == pytest.approx(0.01, abs=1e-12)
    assert not check.passed
    result.position_upper = result.position_upper.copy()
    result.position_upper[j] += 0.02  # the file's own limit, looser than the URDF's
    check = verify(result, rate=100)
    assert check.joints[j].angle_excess < 0 and not check.passed
    assert any("left_elbow_joint': upper" in line and "looser than the URDF" in line
               for line in check.failures())
    result.allow_looser = True  # as a run with limits.allow_looser: true records it
    check = verify(result, rate=100)
    assert check.passed and "limits.allow_looser" in check.table()


INTO_THE_BODY = {  # postures that put the left arm into the body
    "talos": {"arm_left_1_joint": -3.0},
    "g1": {"left_shoulder_roll_joint": -0.95},
    "romeo": {"LShoulderPitch": 1.5, "LElbowYaw": -1.3},
}


@pytest.mark.parametrize("name", sorted(INTO_THE_BODY))
def test_mesh_check_finds_an_arm_in_the_body(name):
    r = robot(name)
    safe = safe_posture(name)
    clear = verify(constant_result(name, safe, 0.2), rate=20, meshes=True)
    assert all(p.contact_samples == 0 for p in clear.pairs), clear.table()
    assert min(p.min_distance for p in clear.pairs) > 0
    crossed = safe.copy()
    for joint, value in INTO_THE_BODY[name].items():
        crossed[r.joint_names.index(joint)] = value
    bad = verify(constant_result(name, crossed, 0.2), rate=20, meshes=True)
    hits = [p for p in bad.pairs if p.contact_samples]
    assert hits, bad.table()
    assert all(p.min_distance <= 0 and p.contact_samples == 5 for p in hits)
    assert any(f.startswith("collision ") for f in bad.failures())


def test_collision_pairs_cross_an_arm_only():
    r = robot("talos")
    geom, _ = collision_model(r)
    names = [(geom.geometryObjects[p.first].name, geom.geometryObjects[p.second].name)
             for p in geom.collisionPairs]
    assert ("leg_left_3_link_0", "gripper_left_base_link_0") in names
    assert not any("leg" in a and "leg" in b for a, b in names)
    assert any("arm_left" in a + b and "arm_right" in a + b for a, b in names)


def test_hand_errors_against_the_symbolic_forward_kinematics():
    """Reference hands placed by the CasADi FK of the curve, then moved 1 cm: 1 cm RMS."""
    rob, motion = robot("talos"), excerpt_motion("talos", 1.0)
    spline = bspline.decompose_redundant(motion.times, motion.angles, 20)
    frames = motion.hand_frames
    fk = frame_placements(rob.model, frames)
    hands = np.array([np.array(fk(q)[0]).T for q in spline.evaluate(motion.times)])
    hands[:, 0, 2] += 0.01
    result = Result.from_robot(rob, spline, motion.times, motion.angles, frames, hands)
    errors = hand_errors(result)
    assert errors[frames[0]]["rms"] == pytest.approx(0.01, abs=1e-9)
    assert errors[frames[1]]["max"] < 1e-9


def test_against_clip_only():
    """Issue 3's yardstick: a curve equal to the clipped fit scores 1; a curve 0.1 rad off on
    every joint scores the RMS of the two errors combined over the clip-only one; with a
    capsule model, the share of the clip-only fit in collision (1 with the arms hanging
    straight, the hands in the thighs; 0 with the arms abducted 1 rad: 2.3 cm of clearance)."""
    from dataclasses import replace

    from splinemotion.collision import default_model
    from splinemotion.verify import against_clip_only

    r = robot("talos")
    motion = excerpt_motion("talos", 1.0)
    fit = bspline.decompose_redundant(motion.times, motion.angles, 20.0)
    clipped = Spline(np.clip(fit.control_points, r.position_lower, r.position_upper),
                     fit.knot_period, fit.start_time)
    exact = against_clip_only(Result.from_robot(r, clipped, motion.times, motion.angles))
    error = clipped.evaluate(motion.times) - motion.angles
    assert exact["clip_only_rms"] == pytest.approx(np.sqrt((error**2).mean()), rel=1e-12)
    assert exact["ratio"] == pytest.approx(1.0, abs=1e-12)
    assert "clip_only_in_collision" not in exact
    shifted = Spline(clipped.control_points + 0.1, fit.knot_period, fit.start_time)
    moved = against_clip_only(Result.from_robot(r, shifted, motion.times, motion.angles))
    assert moved["ratio"] == pytest.approx(
        np.sqrt(((error + 0.1) ** 2).mean()) / exact["clip_only_rms"], rel=1e-9)
    model = default_model("talos")
    safe = safe_posture("talos")
    for side, sign in (("left", 1), ("right", -1)):
        safe[r.joint_names.index(f"arm_{side}_2_joint")] = sign * 1.0
    hanging = np.zeros(r.n_joints)
    for posture, share in ((safe, 0.0), (hanging, 1.0)):
        result = replace(constant_result("talos", posture), collision_model=model)
        assert against_clip_only(result)["clip_only_in_collision"] == share


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_non_finite_control_points_fail(value):
    result = constant_result("talos", safe_posture("talos"))
    result.spline.control_points[5, 3] = value
    check = verify(result, rate=100)
    assert not check.passed and not check.complete
    assert check.failures() == ["control_points holds a non-finite value "
                                f"({result.spline.control_points[5, 3]})"]
    assert check.verdict().startswith("FAIL") and check.table().count("PASS") == 0
    assert check.summary()["worst_torque_ratio"] is None


@pytest.mark.parametrize("field", ["torque_limit", "velocity_limit", "position_upper",
                                   "armature", "locked_joint_values", "reference_time"])
def test_non_finite_limits_armature_or_times_fail(field):
    result = constant_result("talos", safe_posture("talos"))
    values = np.array(getattr(result, field), dtype=float)
    values[1] = np.nan
    setattr(result, field, values)
    check = verify(result, rate=100)
    assert not check.passed
    assert check.failures()[0].startswith(f"{field} holds a non-finite value")


def test_a_curve_whose_samples_overflow_fails():
    result = constant_result("talos", safe_posture("talos"))
    result.spline.control_points[4:6, 0] = [1e307, -1e307]  # finite points, infinite torque
    check = verify(result, rate=100)
    assert not check.passed
    assert "samples are not finite" in check.failures()[0]


@pytest.mark.parametrize("tolerance", [dict(angle=np.nan), dict(velocity=np.nan),
                                       dict(torque=np.inf), dict(torque=-1.0),
                                       dict(velocity=10.0), dict(distance=np.nan)])
def test_nan_or_nonsense_tolerances_are_refused(tolerance):
    with pytest.raises(UserError, match=f"{next(iter(tolerance))} tolerance must be a finite"):
        Tolerances(**tolerance)


def test_an_oversized_curve_is_refused_before_sampling():
    result = constant_result("talos", safe_posture("talos"))
    result.spline = Spline(result.spline.control_points, 1e6)
    with pytest.raises(UserError, match="more than the 5e\\+07 values the check holds"):
        verify(result)


FIELDS = ("control_points", "position_lower", "position_upper", "velocity_limit",
          "torque_limit", "armature", "reference_time")
ODD_VALUES = st.sampled_from([np.nan, np.inf, -np.inf, 0.0, -1.0, 1e308, -1e308, 1e-300,
                              5e-324, 1e6])


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.sampled_from(FIELDS), st.integers(0, 10_000), ODD_VALUES),
                min_size=1, max_size=3))
def test_the_verifier_never_passes_a_non_finite_file(edits):
    """Property: odd values written anywhere into a result (NaN, inf, huge, zero, negative
    limits) never give a PASS unless every number is finite and the curve meets limits at
    least as tight as the URDF's; the verifier answers or raises UserError, nothing else."""
    result = constant_result("talos", safe_posture("talos"), duration=0.5)
    arrays = {key: np.array(getattr(result, key) if key != "control_points"
                            else result.spline.control_points, dtype=float) for key in FIELDS}
    for key, index, value in edits:
        arrays[key].flat[index % arrays[key].size] = value
    result.spline = Spline(arrays.pop("control_points"), result.spline.knot_period)
    for key, value in arrays.items():
        setattr(result, key, value)
    try:
        check = verify(result, rate=50)
    except UserError:
        return
    finite = all(np.all(np.isfinite(v)) for v in (*arrays.values(),
                                                    result.spline.control_points))
    if not finite:
        assert not check.passed and check.verdict().startswith("FAIL")
    if check.passed:
        assert finite and np.all(result.velocity_limit <= robot("talos").velocity_limit)
        assert np.all(result.torque_limit <= robot("talos").torque_limit)
        json.dumps(check.summary(), allow_nan=False)


def test_a_mesh_whose_hull_coal_cannot_build_stays_a_mesh():
    """Centauro's collision meshes include one whose convex hull coal refuses ("Too many
    neighbors"): it is kept as a mesh (exact surface distances), the others become hulls,
    and nothing raises."""
    from pathlib import Path

    import coal

    from splinemotion.mesh_check import _convex_hulls
    from splinemotion.robot import load_robot

    spec = Path(__file__).resolve().parents[1] / "robots" / "centauro.yaml"
    geometry, _ = collision_model(load_robot(str(spec)))
    refused = []
    for obj in geometry.copy().geometryObjects:
        if hasattr(obj.geometry, "buildConvexHull"):
            try:
                obj.geometry.buildConvexHull(True, "Qt")
            except RuntimeError:
                refused.append(obj.name)
    assert refused
    kinds = {o.name: type(o.geometry) for o in _convex_hulls(geometry).geometryObjects}
    assert all(not issubclass(kinds[name], coal.ConvexBase) for name in refused)
    assert sum(issubclass(kind, coal.ConvexBase) for kind in kinds.values()) > len(refused)
