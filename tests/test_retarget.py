"""Retargeting, raw mode (the paper's Theta(n)): fidelity to the performer, continuity, no
clipping, hand positions. The feasible mode: test_feasible.py."""

from dataclasses import replace

import numpy as np
import pinocchio as pin
import pytest

from conftest import CLIPS, clip_path, excerpt_motion, robot
from splinemotion.bvh import load_clip
from splinemotion.retarget import (
    IkSettings,
    RetargetedMotion,
    _Ik,
    human_features,
    retarget,
    step_bounds,
)
from splinemotion.robot import BUILT_IN_ROBOTS, load_spec

ROBOT_NAMES = BUILT_IN_ROBOTS


def robot_directions(r, angles):
    """Robot arm-segment unit vectors, by Pinocchio's own forward kinematics."""
    out = {}
    for q in angles:
        pin.framesForwardKinematics(r.model, r.data, q)
        for arm in r.spec.arms:
            p = [r.data.oMf[r.frame_id(f)].translation for f in (arm.shoulder, arm.elbow,
                                                                 arm.wrist, arm.hand)]
            for k, seg in enumerate(("upper_arm", "forearm", "hand")):
                d = p[k + 1] - p[k]
                out.setdefault(f"{arm.side}_{seg}", []).append(d / np.linalg.norm(d))
    return {k: np.array(v) for k, v in out.items()}


@pytest.mark.parametrize("name", ROBOT_NAMES)
def test_arm_segments_follow_the_performer(name):
    motion = excerpt_motion(name)
    human = human_features(load_clip(None, 0.0, 2.0))
    directions = robot_directions(robot(name), motion.angles)
    for key in ("left_upper_arm", "left_forearm", "right_upper_arm", "right_forearm"):
        cos = np.einsum("ni,ni->n", directions[key], human.directions[key])
        error = np.degrees(np.arccos(np.clip(cos, -1, 1)))
        assert np.sqrt((error**2).mean()) < 3.0, key
        assert error.max() < 15.0, key


@pytest.mark.parametrize("name", ROBOT_NAMES)
def test_elbow_bends_like_the_performers(name):
    """The elbow flexion axis matches the performer's: the robot's elbow bends to the side
    its limits allow (no hyper-extension branch)."""
    r, motion = robot(name), excerpt_motion(name)
    for arm in r.spec.arms:
        j = r.joint_names.index(arm.elbow_joint)
        span = r.position_upper[j] - r.position_lower[j]
        assert motion.angles[:, j].min() >= r.position_lower[j] - 0.05 * span
        assert motion.angles[:, j].max() <= r.position_upper[j] + 0.05 * span


def test_theta_is_not_clipped_to_the_limits():
    """Talos' left shoulder cannot adduct (arm_left_2 >= 0); the dancer's arm hangs slightly
    across the body, and Theta says so instead of clipping."""
    r, motion = robot("talos"), excerpt_motion("talos")
    j = r.joint_names.index("arm_left_2_joint")
    assert motion.angles[:, j].min() < r.position_lower[j] - 0.01


@pytest.mark.parametrize("name", ROBOT_NAMES)
def test_hand_positions_are_the_scaled_performer_arm(name):
    r, motion = robot(name), excerpt_motion(name)
    clip = load_clip(None, 0.0, 2.0)
    human = human_features(clip)
    ik = _Ik(r, IkSettings())
    assert motion.hand_positions.shape == (len(motion.times), 2, 3)
    for h, arm in enumerate(r.spec.arms):
        scale = sum(ik.lengths[arm.side][:2]) / human.arm_length[arm.side]
        wrist = []
        for i, q in enumerate(motion.angles):
            pin.framesForwardKinematics(r.model, r.data, q)
            shoulder = r.data.oMf[r.frame_id(arm.shoulder)].translation
            expected = shoulder + scale * human.shoulder_to_wrist[arm.side][i]
            assert np.allclose(motion.hand_positions[i, h], expected, atol=1e-12)
            wrist.append(r.data.oMf[r.frame_id(arm.wrist)].translation.copy())
        # the robot's wrist is near Pos(n); they differ by the arms' proportions (CMU's
        # forearms are short) when the elbow bends
        gap = np.linalg.norm(np.array(wrist) - motion.hand_positions[:, h], axis=1)
        assert gap.max() < 0.25 * scale * human.arm_length[arm.side]
        assert motion.hand_frames[h] == arm.wrist


def test_motion_file_round_trip(tmp_path):
    motion = excerpt_motion("g1")
    motion.save(tmp_path / "motion.npz")
    back = RetargetedMotion.load(tmp_path / "motion.npz")
    assert back.robot == "g1" and back.joint_names == motion.joint_names
    assert np.array_equal(back.angles, motion.angles)
    assert np.array_equal(back.hand_positions, motion.hand_positions)


@pytest.mark.parametrize("name", ROBOT_NAMES)
@pytest.mark.parametrize("clip", CLIPS)
def test_every_clip_is_continuous(clip, name):
    """Acceptance: no frame-to-frame jump larger than the performer's.

    Measure: the largest |Theta_j(n+1) - Theta_j(n)| over joints and frames never exceeds the
    performer's largest per-frame turn (torso/head rotation angle, arm-segment direction and
    elbow-axis turn) in the clip; and at every frame it stays within the performer's largest
    turn in the surrounding 0.1 s plus 0.02 rad.
    """
    motion = load_clip(str(clip_path(clip)))
    settings = IkSettings()
    result = retarget(motion, robot(name), settings, mode="raw")
    steps = np.abs(np.diff(result.angles, axis=0)).max(axis=1)
    human = human_features(motion)
    assert steps.max() <= result.stats["max_human_step"] + 1e-12
    assert np.all(steps <= step_bounds(human, settings) + 1e-12)
    assert result.stats["arm_direction_error_rms_deg"] < 10.0
    assert np.all(np.isfinite(result.angles))


def test_features_in_a_base_facing_minus_x():
    """A base whose forward is -x (up z): every direction has x and y negated, the chest
    rotation is conjugated (closed form: a half turn about z), lengths kept."""

    human = human_features(load_clip(None, 0.0, 0.5))
    spec = replace(load_spec("talos"), base_axes=("-x", "z"))
    turn = np.diag([-1.0, -1.0, 1.0])
    np.testing.assert_array_equal(spec.base_rotation, turn)
    assert human.in_base(load_spec("talos").base_rotation) is human
    based = human.in_base(spec.base_rotation)
    for key, value in human.directions.items():
        np.testing.assert_allclose(based.directions[key], value * [-1, -1, 1], atol=1e-15)
    np.testing.assert_allclose(based.torso, turn @ human.torso @ turn, atol=1e-15)
    np.testing.assert_allclose(based.shoulder_to_wrist["left"],
                               human.shoulder_to_wrist["left"] * [-1, -1, 1], atol=1e-15)
    up_forward = replace(spec, base_axes=("y", "x")).base_rotation  # forward y, up x
    np.testing.assert_allclose(up_forward @ [1, 0, 0], [0, 1, 0])
    np.testing.assert_allclose(up_forward @ [0, 0, 1], [1, 0, 0])
    assert np.linalg.det(up_forward) == pytest.approx(1.0)


@pytest.mark.parametrize("name", ROBOT_NAMES)
def test_the_performer_skeleton_is_the_bvh_scaled_to_the_robot_arms(name):
    """Bones keep the BVH's rest lengths times one scale (the robot's arms, by Pinocchio's
    frames, over the performer's, by the BVH offsets); the first shoulder midpoint sits on
    the robot's; the performer stands up and faces the robot's forward."""
    r, motion = robot(name), excerpt_motion(name)
    clip = load_clip(None, 0.0, 2.0)
    points, parents = motion.performer_points, motion.performer_parents
    assert points.shape == (len(motion.times), len(clip.joint_names), 3)
    np.testing.assert_array_equal(parents, clip.parents)
    pin.framesForwardKinematics(r.model, r.data, np.zeros(r.n_joints))
    robot_arm, human_arm = [], []
    for arm in r.spec.arms:
        s, e, w = (r.data.oMf[r.frame_id(f)].translation for f in (arm.shoulder, arm.elbow,
                                                                    arm.wrist))
        robot_arm.append(np.linalg.norm(e - s) + np.linalg.norm(w - e))
        side = "Left" if arm.side == "left" else "Right"
        human_arm.append(sum(np.linalg.norm(clip.offsets[clip.index(f"{side}{b}")])
                             for b in ("ForeArm", "Hand")))
    scale = np.mean(np.array(robot_arm) / np.array(human_arm))
    child = np.flatnonzero(parents >= 0)
    bones = np.linalg.norm(points[:, child] - points[:, parents[child]], axis=2)
    np.testing.assert_allclose(bones, np.broadcast_to(
        scale * np.linalg.norm(clip.offsets[child], axis=1), bones.shape), rtol=1e-9,
        atol=1e-12)
    pin.framesForwardKinematics(r.model, r.data, motion.angles[0])
    robot_mid = np.mean([r.data.oMf[r.frame_id(a.shoulder)].translation
                         for a in r.spec.arms], axis=0)
    performer_mid = 0.5 * (points[0, clip.index("LeftArm")] + points[0, clip.index("RightArm")])
    np.testing.assert_allclose(performer_mid, robot_mid, atol=1e-9)
    up = points[0, clip.index("Head")] - points[0, clip.index("Hips")]
    left = points[0, clip.index("LeftArm")] - points[0, clip.index("RightArm")]
    assert np.degrees(np.arccos(up[2] / np.linalg.norm(up))) < 25.0
    assert np.degrees(np.arccos(left[1] / np.linalg.norm(left))) < 30.0
