"""The filtering approach on a real clip, checked by the 1 kHz verifier."""

import numpy as np
import pytest

from conftest import clip_path, excerpt_motion, robot
from splinemotion import bspline
from splinemotion.bvh import load_clip
from splinemotion.collision import default_model
from splinemotion.feasible import FeasibleSettings
from splinemotion.filtering import (
    PREVIEW_TRUST,
    FilterSettings,
    filter_motion,
    pollard_baseline,
)
from splinemotion.result import Result
from splinemotion.retarget import retarget
from splinemotion.robot import load_robot
from splinemotion.verify import hand_errors, verify


def run_filter(name="talos", **settings):
    r, motion = robot(name), excerpt_motion(name)
    spline, report = filter_motion(motion.times, motion.angles, r, None,
                                   FilterSettings(**{"collision": False, "mode": "paper",
                                                     **settings}))
    result = Result.from_robot(r, spline, motion.times, motion.angles)
    return spline, report, verify(result, 1000.0), motion


def test_sweep_holds_every_limit_at_1khz_at_half_torque_with_collision():
    """The default mode on the bundled clip with half Talos' torque and the capsule model:
    angle, velocity, torque (<= 1.01 x) and capsule clearance all hold at 1 kHz, while the
    paper's filter leaves torque and contacts (the numbers the sweep is there for; the paper's
    filter with one collision pass and no critical-distance raises, 26 s here against 69 s
    with its default 4, which leave the same: torque 1.58 x, capsules -0.14 m)."""
    r = load_robot("talos", torque_scale=0.5)
    motion, model = excerpt_motion("talos"), default_model("talos")
    checks = {}
    for mode in ("sweep", "paper"):
        spline, report = filter_motion(motion.times, motion.angles, r, model,
                                       FilterSettings(mode=mode, collision_rounds=0))
        result = Result.from_robot(r, spline, motion.times, motion.angles,
                                   collision_model=model)
        checks[mode] = (verify(result, 1000.0).summary(), report)
    summary, report = checks["sweep"]
    assert summary["worst_angle_excess"] <= 1e-9
    assert summary["worst_velocity_ratio"] <= 1.0 + 1e-9
    assert summary["worst_torque_ratio"] <= 1.01
    assert summary["min_capsule_clearance"] >= 0.0
    assert report.relaxed == [] and "torque" in report.holds and "collision" in report.holds
    paper = checks["paper"][0]
    assert paper["worst_torque_ratio"] > 1.05 or paper["min_capsule_clearance"] < 0.0


def test_sweep_keeps_a_fixed_end():
    r, motion = robot("talos"), excerpt_motion("talos")
    spline, _ = filter_motion(motion.times, motion.angles, r, None,
                              FilterSettings(collision=False, fixed_end=True))
    plain = bspline.decompose_redundant(motion.times, motion.angles, 20).control_points
    expected = np.clip(plain, r.position_lower, r.position_upper)
    assert np.array_equal(spline.control_points[:3], expected[:3])
    assert np.array_equal(spline.control_points[-3:], expected[-3:])
    assert not np.array_equal(spline.control_points[3:-3], expected[3:-3])


def test_angle_and_velocity_hold_at_1khz_on_a_real_clip():
    raw = excerpt_motion("talos")
    r = robot("talos")
    plain = bspline.decompose_redundant(raw.times, raw.angles, 20)
    raw_check = verify(Result.from_robot(r, plain, raw.times, raw.angles), 1000.0)
    assert raw_check.summary()["worst_velocity_ratio"] > 1.5  # the raw motion is too fast
    spline, report, check, _ = run_filter()
    summary = check.summary()
    assert summary["worst_angle_excess"] <= 1e-9
    assert summary["worst_velocity_ratio"] <= 1.005
    assert summary["worst_torque_ratio"] <= 1.05
    assert "for all t" in report.holds["velocity"] and "for all t" in report.holds["angle"]


def test_the_paper_mid_period_check_leaves_between_knot_overshoot():
    _, report, check, _ = run_filter(velocity_check="mid")
    assert report.holds["velocity"] == "at knots (eq. 3) and mid-periods (eq. 4) only"
    assert 1.0 < check.summary()["worst_velocity_ratio"] < 1.3


def test_fixed_end_pins_three_control_points_unless_angle_wins():
    r, motion = robot("talos"), excerpt_motion("talos")
    spline, _ = filter_motion(motion.times, motion.angles, r, None,
                              FilterSettings(collision=False, fixed_end=True, mode="paper"))
    plain = bspline.decompose_redundant(motion.times, motion.angles, 20).control_points
    expected = np.clip(plain, r.position_lower, r.position_upper)
    assert np.array_equal(spline.control_points[:3], expected[:3])
    assert np.array_equal(spline.control_points[-3:], expected[-3:])


def test_redundant_decomposition_fixes_the_end_point_error():
    """Fig. 3 in numbers: the end-point error of the conventional decomposition."""
    motion = excerpt_motion("talos")
    ends = []
    for method in ("conventional", "redundant"):
        spline = bspline.DECOMPOSITIONS[method](motion.times, motion.angles, 20)
        error = bspline.tracking_error(spline, motion.times, motion.angles)
        ends.append(error[[0, -1]].max())
    assert ends[1] < 1e-12 < 0.01 < ends[0]


def test_pollard_baseline_scales_and_clips():
    r, motion = robot("talos"), excerpt_motion("talos")
    out = pollard_baseline(motion.times, motion.angles, r)
    assert np.all(out >= r.position_lower - 1e-12) and np.all(out <= r.position_upper + 1e-12)
    speed = np.abs(np.diff(out, axis=0)) / np.diff(motion.times)[:, None]
    assert np.all(speed <= r.velocity_limit * (1 + 1e-9))
    _, report, baseline, _ = run_filter(mode="pollard")
    assert baseline.summary()["worst_angle_excess"] <= 1e-9
    assert report.passes_run == 0  # none of the paper's filters ran


@pytest.mark.parametrize("settings, message", [
    (dict(decomposition="wavelet"), "filter.decomposition must be one of redundant, conventional"),
])
def test_bad_settings(settings, message):
    from splinemotion.errors import UserError

    with pytest.raises(UserError, match=message):
        run_filter(**settings)


def test_the_preview_brings_the_hands_nearer_on_a_fast_clip():
    """CMU 05_03 (1-4 s) on Talos at its real limits, the feasible reference (up to ~10 x the
    torque limit where it is fast): the sweep of the preview keeps the hands nearer the
    performer's than the sweep of the reference itself, which chases it ready to stop at
    every point; both pass the 1 kHz verifier with the capsule model."""
    r, model = robot("talos"), default_model("talos")
    motion = retarget(load_clip(str(clip_path("cmu_05_03")), 1.0, 3.0), r)
    hands = {}
    for preview in (True, False):
        spline, report = filter_motion(motion.times, motion.angles, r, model,
                                       FilterSettings(preview=preview))
        result = Result.of_motion(r, spline, motion, model)
        assert verify(result, 1000.0).passed and report.relaxed == []
        hands[preview] = max(e["rms"] for e in hand_errors(result).values())
        assert (report.preview is not None) == preview
    assert hands[True] < 0.6 * hands[False]


def test_a_preview_that_cannot_reach_the_limits_is_not_followed():
    """CMU 05_03 (0-2 s) at half Talos' torque: the preview stays past its torque and
    velocity shares by more than ``PREVIEW_TRUST`` (the reference, not held to the velocity
    limits, asks 30 x the torque), so the sweep runs on the reference itself: the same curve
    as without a preview, and it passes the 1 kHz verifier."""
    r, model = load_robot("talos", torque_scale=0.5), default_model("talos")
    motion = retarget(load_clip(str(clip_path("cmu_05_03")), 0.0, 2.0), r,
                      feasible=FeasibleSettings(velocity_share=0.0))
    runs = {preview: filter_motion(motion.times, motion.angles, r, model,
                                   FilterSettings(preview=preview))
            for preview in (True, False)}
    (spline, report), (plain, _) = runs[True], runs[False]
    assert report.preview is not None and report.preview.excess > PREVIEW_TRUST
    assert np.array_equal(spline.control_points, plain.control_points)
    assert verify(Result.of_motion(r, spline, motion, model), 1000.0).passed
