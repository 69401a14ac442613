"""Many postures at once against Pinocchio's one-at-a-time kinematics."""

import numpy as np
import pinocchio as pin
import pytest

from splinemotion.collision import Evaluator, default_model
from splinemotion.kinematics import TreeKinematics
from splinemotion.robot import load_robot


def pinocchio_placements(model: pin.Model, frames: list[int], q: np.ndarray):
    """Frame rotations (N, F, 3, 3), positions (N, F, 3), world Jacobians (N, 6, nv)."""
    data = model.createData()
    rot = np.empty((len(q), len(frames), 3, 3))
    pos = np.empty((len(q), len(frames), 3))
    jac = np.empty((len(q), 6, model.nv))
    for n, qn in enumerate(q):
        jac[n] = pin.computeJointJacobians(model, data, qn)
        for k, f in enumerate(frames):
            placement = pin.updateFramePlacement(model, data, f)
            rot[n, k], pos[n, k] = placement.rotation, placement.translation
    return rot, pos, jac


def check(model: pin.Model, frames: list[int], q: np.ndarray) -> None:
    rot, pos, jac = TreeKinematics(model, frames).placements(q, jacobians=True)
    expected = pinocchio_placements(model, frames, q)
    for ours, theirs in zip((rot, pos, jac), expected):
        assert ours.shape == theirs.shape
        np.testing.assert_allclose(ours, theirs, atol=1e-12)
    alone = TreeKinematics(model, frames).placements(q)
    assert alone[2] is None
    np.testing.assert_allclose(alone[1], pos, atol=0.0)


@pytest.mark.parametrize("name", ["talos", "romeo", "g1"])
def test_collision_frames_match_pinocchio(name):
    robot = load_robot(name)
    frames = Evaluator(robot, default_model(name)).frame_ids
    q = np.random.default_rng(0).uniform(robot.position_lower, robot.position_upper,
                                         (200, robot.n_joints))
    check(robot.model, frames, q)


def test_prismatic_and_unaligned_joints_match_pinocchio():
    """A chain the bundled robots do not have: a revolute joint about a tilted axis, a
    prismatic one along another, a revolute X joint, frames offset and turned."""
    model = pin.Model()
    rng = np.random.default_rng(1)
    parent = 0
    axes = [pin.JointModelRevoluteUnaligned(np.array([1.0, 2.0, -0.5]) / np.sqrt(5.25)),
            pin.JointModelPrismaticUnaligned(np.array([0.0, 0.6, 0.8])),
            pin.JointModelRX(), pin.JointModelPY()]
    frames = []
    for k, joint in enumerate(axes):
        placement = pin.SE3(pin.exp3(rng.normal(size=3)), rng.normal(size=3))
        parent = model.addJoint(parent, joint, placement, f"j{k}")
        model.appendBodyToJoint(parent, pin.Inertia.Random(), pin.SE3.Identity())
        frames.append(model.addFrame(pin.Frame(f"f{k}", parent, 0, pin.SE3(
            pin.exp3(rng.normal(size=3)), rng.normal(size=3)), pin.FrameType.OP_FRAME)))
    q = rng.uniform(-2.0, 2.0, (50, model.nq))
    check(model, frames, q)
