"""The IK's CasADi normal equations against Pinocchio's kinematics (the residual's value,
row by row) and central finite differences (its half gradient and Gauss-Newton matrix)."""

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation

from conftest import robot
from splinemotion.bvh import load_clip
from splinemotion.ik_function import _log3
from splinemotion.retarget import FrameTargets, IkSettings, _Ik, human_features
from splinemotion.robot import BUILT_IN_ROBOTS


def pinocchio_residual(ik, q, targets):
    """The IK's rows at q from Pinocchio's frame placements (the module docstring's list)."""
    model, data, s = ik.model, ik.model.createData(), ik.s
    pin.framesForwardKinematics(model, data, q)
    rows = []
    frames = [ik.torso] + ([ik.head] if ik.head is not None else [])
    orientation = targets["orientation_targets"].reshape(len(frames), 3, 3)  # each R' by rows
    for k, (frame, weight) in enumerate(zip(frames, (s.torso, s.head))):
        rows.append(weight * pin.log3(orientation[k] @ data.oMf[frame].rotation))
    world = np.array([data.oMf[f].translation for f in ik.arm_frames])
    goal = targets["arm_goal"].reshape(3, -1).T
    rows.append((ik.arm_map @ world - goal).ravel())
    elbow = targets["elbow_targets"].reshape(-1, 3)
    for k, (joint, axis, sign) in enumerate(ik.elbows.values()):
        rows.append(s.elbow * (sign * data.oMi[joint].rotation @ axis - elbow[k]))
    clipped = np.clip(q, ik.robot.position_lower, ik.robot.position_upper)
    rows += [np.sqrt(s.previous) * (q - targets["previous"]), np.sqrt(s.rest) * (q - ik.q_init),
             np.sqrt(s.limits) * (q - clipped)]
    return np.concatenate(rows)


@pytest.mark.parametrize("name", BUILT_IN_ROBOTS)
def test_normal_equations_match_pinocchio_and_finite_differences(name):
    r = robot(name)
    ik = _Ik(r, IkSettings(hand_position=10.0))
    human = human_features(load_clip(None, 0.0, 0.5)).in_base(r.spec.base_rotation)
    rng = np.random.default_rng(4)
    for frame in (0, 30):
        q = rng.uniform(r.position_lower - 0.2, r.position_upper + 0.2)  # some past a limit
        targets = FrameTargets(ik, human).at(frame, ik.q_init)
        residual = pinocchio_residual(ik, q, targets)
        normal = ik.residual(q, targets)
        assert normal.cost == pytest.approx(residual @ residual, rel=1e-12)
        step = 1e-6
        jacobian = np.column_stack([
            (pinocchio_residual(ik, q + step * e, targets)
             - pinocchio_residual(ik, q - step * e, targets)) / (2 * step)
            for e in np.eye(r.n_joints)])
        np.testing.assert_allclose(normal.gradient, jacobian.T @ residual, atol=1e-5)
        np.testing.assert_allclose(normal.hessian, jacobian.T @ jacobian, atol=1e-5)


def test_log3_near_and_at_the_identity_is_finite_and_exact():
    """The series branch (angles below ~1e-3 rad) and the acos branch both match
    Pinocchio's log3, and the derivative stays finite at the identity (CasADi evaluates both
    branches)."""
    matrix = ca.SX.sym("R", 3, 3)
    log = ca.Function("log", [matrix], [_log3(matrix), ca.jacobian(_log3(matrix), matrix)])
    for angle in (0.0, 1e-7, 1e-4, 0.3, 2.5):
        rotation = Rotation.from_rotvec(angle * np.array([0.6, -0.8, 0.0])).as_matrix()
        value, derivative = (np.array(v) for v in log(rotation))
        np.testing.assert_allclose(value.ravel(), pin.log3(rotation), atol=1e-10)
        assert np.isfinite(derivative).all()
