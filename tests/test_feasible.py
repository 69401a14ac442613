"""Feasible retargeting: within the angle limits and the capsule model at every frame, as
continuous as the performer, and nearer the performer's hands than the clipped raw IK."""

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation

from conftest import CLIPS, clip_path, excerpt_motion, robot
from splinemotion import bspline
from splinemotion.bvh import load_clip
from splinemotion.collision import Evaluator, default_model
from splinemotion.errors import UserError
from splinemotion.feasible import FeasibleIk, FeasibleSettings
from splinemotion.filtering import filter_motion
from splinemotion.realtime import StreamSettings, stream_motion
from splinemotion.result import Result
from splinemotion.retarget import (
    FrameTargets,
    IkSettings,
    _Ik,
    human_features,
    retarget,
)
from splinemotion.robot import BUILT_IN_ROBOTS, load_robot
from splinemotion.verify import arm_direction_errors, hand_errors, verify

ROBOT_NAMES = BUILT_IN_ROBOTS


def shoulder_to_wrist(r, q, arm):
    """The robot's shoulder-to-wrist vector at posture q, by Pinocchio's kinematics."""
    pin.framesForwardKinematics(r.model, r.data, q)
    return (r.data.oMf[r.frame_id(arm.wrist)].translation
            - r.data.oMf[r.frame_id(arm.shoulder)].translation)


@pytest.mark.parametrize("name", ROBOT_NAMES)
@pytest.mark.parametrize("clip", CLIPS)
def test_every_frame_is_within_the_limits_and_as_continuous_as_the_performer(clip, name):
    """Acceptance: angle limits and capsule clearance (every pair, measured in full) hold at
    every frame; the largest joint step is within the performer's largest step, and each
    joint's frame-to-frame speed within its velocity limit (``velocity_share`` 1)."""
    r = robot(name)
    motion = load_clip(str(clip_path(clip)))
    result = retarget(motion, r)
    assert result.mode == "feasible"
    q = result.angles
    assert np.all(np.isfinite(q))
    assert (q >= r.position_lower).all() and (q <= r.position_upper).all()
    clearance = Evaluator(r, default_model(name)).clearances(q)
    assert clearance.min() >= 0.0, clearance.min()
    steps = np.abs(np.diff(q, axis=0)).max(axis=1)
    assert steps.max() <= performer_step(motion)
    speed = np.abs(np.diff(q, axis=0)) / np.diff(result.times)[:, None]
    assert (speed <= r.velocity_limit * (1.0 + 1e-9)).all(), (speed / r.velocity_limit).max()


def test_the_velocity_bound_is_what_keeps_a_fast_dance_within_the_robot_s_speed():
    """CMU 05_03 (a fast dance) on Talos: without the bound (share 0) the reference's joints
    move far past their velocity limits; with it, within them, and the sweep filter's hands
    (which follow the reference joint by joint) come nearer the performer's."""
    r = robot("talos")
    clip = load_clip(str(clip_path("cmu_05_03")), 0.0, 2.0)
    results = {share: retarget(clip, r, feasible=FeasibleSettings(velocity_share=share))
               for share in (0.0, 1.0)}
    ratio = {share: m.stats["max_frame_velocity_ratio"] for share, m in results.items()}
    assert ratio[0.0] > 2.0 and ratio[1.0] <= 1.0 + 1e-9, ratio
    hands = {}
    for share, motion in results.items():
        spline, _ = filter_motion(motion.times, motion.angles, r, default_model("talos"))
        result = Result.of_motion(r, spline, motion, default_model("talos"))
        hands[share] = max(e["rms"] for e in hand_errors(result).values())
    assert hands[1.0] < hands[0.0], hands


UPPER_BODY = ("Spine", "Neck", "Head", "Shoulder", "Arm", "Hand")


def performer_step(motion) -> float:
    """The performer's largest frame-to-frame joint rotation (rad) over the upper body,
    from the clip's own Euler channels by scipy (independent of the retargeting's features
    and of the step bound ``track`` applies)."""
    column, largest = 0, 0.0
    for name, channels in zip(motion.joint_names, motion.channels):
        rotation = [i for i, c in enumerate(channels) if c.endswith("rotation")]
        if rotation and any(part in name for part in UPPER_BODY):
            order = "".join(channels[i][0].upper() for i in rotation)  # intrinsic, file order
            local = Rotation.from_euler(order, motion.values[:, [column + i for i in rotation]],
                                        degrees=True)
            largest = max(largest, float((local[1:] * local[:-1].inv()).magnitude().max()))
        column += len(channels)
    return largest


def test_a_posture_outside_the_limits_gets_a_nearer_hand_than_the_clipped_raw_one():
    """Where the raw IK leaves the range (Talos' left shoulder cannot adduct), the feasible
    posture's shoulder-to-wrist vector is nearer the performer's (scaled) than that of the
    raw posture clipped to the limits, in RMS and at most of those frames (measured: left
    2.2 against 16.6 cm, every frame; right 7.2 against 10.3 cm, 82 % of the frames, the
    feasible arm also clear of the body)."""
    r = robot("talos")
    raw, feasible = excerpt_motion("talos"), excerpt_motion("talos", mode="feasible")
    human = human_features(load_clip(None, 0.0, 2.0))
    ik = _Ik(r, IkSettings())
    beyond = (raw.angles < r.position_lower - 0.05) | (raw.angles > r.position_upper + 0.05)
    clipped = np.clip(raw.angles, r.position_lower, r.position_upper)
    for arm in r.spec.arms:
        joints = [j for j, n in enumerate(r.joint_names) if f"_{arm.side}_" in n]
        outside = np.flatnonzero(beyond[:, joints].any(axis=1))  # this arm out of range
        assert len(outside) > 20
        scale = ik.arm_scale(arm.side, human)
        goal = scale * human.shoulder_to_wrist[arm.side]
        err_feasible = np.array([np.linalg.norm(shoulder_to_wrist(r, feasible.angles[i], arm)
                                                - goal[i]) for i in outside])
        err_clipped = np.array([np.linalg.norm(shoulder_to_wrist(r, clipped[i], arm)
                                               - goal[i]) for i in outside])
        assert np.sqrt((err_feasible**2).mean()) < np.sqrt((err_clipped**2).mean())
        assert (err_feasible < err_clipped).mean() > 0.75, arm.side


def test_first_frame_inside_the_body_is_moved_out():
    """A start posture whose arm is inside the torso is pushed out of the capsule model."""
    r = robot("talos")
    model = default_model("talos")
    evaluator = Evaluator(r, model)
    rng = np.random.default_rng(1)
    postures = rng.uniform(r.position_lower, r.position_upper, (400, r.n_joints))
    inside = postures[evaluator.clearances(postures).min(axis=1) < -0.02][0]
    ik = _Ik(r, IkSettings(hand_position=10.0))
    human = human_features(load_clip(None, 0.0, 0.5))
    solver = FeasibleIk(ik, model, FeasibleSettings())
    q = solver.first(FrameTargets(ik, human).at(0, inside), [inside])
    assert evaluator.clearances(q).min() >= 0.0
    assert (q >= r.position_lower).all() and (q <= r.position_upper).all()


def test_a_posture_past_the_gravity_bound_does_not_freeze_the_reference():
    """Talos at half torque, CMU 05_03's first 1.5 s: the first frame's static torque is
    past gravity_ratio x the limit, and rows asking to get back under it pushed every QP into
    the capsule model (measured before the fix: 966 postures turned down, every frame the
    first one). The rows now ask only that it grow no further: the reference follows the
    performer (a joint as fast as a good part of its velocity limit, which bounds the steps
    here, the performer being faster), few postures turned down, every frame within the
    limits and clear."""
    r = load_robot("talos", torque_scale=0.5)
    motion = retarget(load_clip(str(clip_path("cmu_05_03")), 0.0, 1.5), r)
    stats = motion.stats
    assert stats["max_frame_velocity_ratio"] > 0.5
    assert stats["rejected_steps"] < 0.1 * len(motion.times)
    assert (motion.angles >= r.position_lower).all()
    assert (motion.angles <= r.position_upper).all()
    assert Evaluator(r, default_model("talos")).clearances(motion.angles).min() >= 0.0


def test_the_reference_holds_its_gravity_from_the_first_frame():
    """Talos at half torque, CMU 05_01's first 1.5 s: the feasible reference's first frame is
    chosen within gravity_ratio x the limit and every later frame stays there (the rows are
    linearized and soft: 2 % of creep allowed), measured with Pinocchio's generalized
    gravity. (Before, the first frame was the start of least task residual whatever its
    gravity, here 1.49 x the torso's limit, and a posture past the bound was only kept from
    growing: 69 % of the clip's frames stayed past 0.9 x.)"""
    r = load_robot("talos", torque_scale=0.5)
    clip = load_clip(str(clip_path("cmu_05_01")), 0.0, 1.5)
    def worst_gravity(angles):
        return np.array([np.max(np.abs(pin.computeGeneralizedGravity(r.model, r.data, q))
                                / r.torque_limit) for q in angles])
    reference = worst_gravity(retarget(clip, r).angles)
    ratio = FeasibleSettings().gravity_ratio
    assert reference[0] <= ratio + 0.01
    assert reference.max() <= ratio + 0.02


def test_stream_of_the_feasible_reference_passes_the_verifier():
    r = robot("talos")
    motion = excerpt_motion("talos", mode="feasible")
    model = default_model("talos")
    stream, _ = stream_motion(r, motion.times, motion.angles,
                              StreamSettings(collision=True), model)
    result = Result.of_motion(r, stream.spline, motion, model)
    check = verify(result, 1000.0)
    assert check.passed, check.failures()
    assert result.reference_mode == "feasible"


def test_arm_direction_errors_against_closed_forms():
    """A curve whose recorded performer directions are its own segments: 0 deg; the same
    directions turned by a known angle about an axis perpendicular to each: that angle."""
    r = robot("g1")
    motion = excerpt_motion("g1", 1.0)
    spline = bspline.decompose_redundant(motion.times, motion.angles, 20.0)
    result = Result.of_motion(r, spline, motion)
    times = motion.times[motion.times <= spline.end_time + 1e-9]
    own = []
    for q in spline.evaluate(times):
        pin.framesForwardKinematics(r.model, r.data, q)
        for arm in r.spec.arms:
            p = [r.data.oMf[r.frame_id(f)].translation for f in (arm.shoulder, arm.elbow,
                                                                 arm.wrist, arm.hand)]
            own += [(b - a) / np.linalg.norm(b - a) for a, b in zip(p, p[1:])]
    own = np.array(own).reshape(len(times), 6, 3)
    result.reference_arm_directions = own
    assert max(e["max"] for e in arm_direction_errors(result).values()) < 1e-5  # (arccos)
    angle = np.radians(17.0)
    normal = np.cross(own, [0.0, 0.0, 1.0])
    normal /= np.linalg.norm(normal, axis=2, keepdims=True)
    result.reference_arm_directions = np.cos(angle) * own + np.sin(angle) * normal
    for errors in arm_direction_errors(result).values():
        assert errors["rms"] == pytest.approx(17.0, abs=1e-6)


@pytest.mark.parametrize(("key", "value"), [("margin", -0.01), ("activation", 0.001),
                                            ("gravity_ratio", 1.5), ("iterations", 0),
                                            ("trust_region", float("nan")),
                                            ("velocity_share", -1.0)])
def test_settings_are_checked(key, value):
    with pytest.raises(UserError, match=f"retarget.{key}"):
        FeasibleSettings(**{key: value}).check()
