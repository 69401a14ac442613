"""Whole runs from a config: an infeasible first posture never freezes one."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pinocchio as pin
import pytest

from conftest import robot
from splinemotion import bspline
from splinemotion.bvh import load_clip
from splinemotion.collision import Evaluator, default_model
from splinemotion.config import load_config
from splinemotion.result import Result
from splinemotion.retarget import retarget
from splinemotion.runs import run
from splinemotion.verify import verify

TORQUE_SCALE = 0.5
DURATION = 2.0


def in_body_start(motion, seed: int = 0):
    """The clip's first posture with its arms moved (normal steps of 0.25 rad, a fixed seed)
    until a capsule pair overlaps by more than 2 cm and gravity alone needs more than 1.1 x
    the run's torque limits: a posture the robot can neither reach nor hold."""
    r = robot("talos")
    evaluator = Evaluator(r, default_model("talos"))
    arms = np.array(["arm" in name for name in r.joint_names])
    rng = np.random.default_rng(seed)
    while True:
        q = np.clip(motion.angles[0] + arms * rng.normal(0.0, 0.25, r.n_joints),
                    r.position_lower, r.position_upper)
        clearance = evaluator.clearances(q[None]).min()
        gravity = np.abs(pin.computeGeneralizedGravity(r.model, r.data, q)
                         / (TORQUE_SCALE * r.torque_limit)).max()
        if clearance < -0.02 and gravity > 1.1:
            return q, clearance, gravity


@pytest.fixture(scope="module")
def motions(tmp_path_factory):
    """The bundled clip's feasible reference, and the same with its first 0.1 s put at the
    in-body posture (blended back into the clip over the next 0.3 s)."""
    folder = tmp_path_factory.mktemp("starts")
    motion = retarget(load_clip(None, 0.0, DURATION), robot("talos"))
    start, clearance, gravity = in_body_start(motion)
    blend = np.clip((motion.times - 0.1) / 0.3, 0.0, 1.0)[:, None]
    bad = replace(motion, angles=(1 - blend) * start + blend * motion.angles)
    motion.save(folder / "clip.npz")
    bad.save(folder / "in_body.npz")
    return folder, motion, (clearance, gravity)


def tracking_after(result: Result, motion, after: float = 1.0) -> float:
    """RMS angle error (rad) to the clip's reference from ``after`` seconds on."""
    t = motion.times[(motion.times >= after) & (motion.times <= result.spline.end_time)]
    error = result.spline.evaluate(t) - motion.angles[np.searchsorted(motion.times, t)]
    return float(np.sqrt((error**2).mean()))


@pytest.mark.parametrize("approach", ["filter", "stream", "optimization"])
def test_an_infeasible_start_is_left_and_the_motion_followed(motions, approach):
    """Acceptance (issue 18, item 4): started inside the body at a posture gravity alone
    overloads, each approach moves to a posture within every limit, passes the 1 kHz and
    mesh re-check, and after the first second tracks within 1.2 x of the same clip started
    feasibly."""
    folder, motion, (clearance, gravity) = motions
    assert clearance < -0.02 and gravity > 1.1
    errors = {}
    for name in ("clip", "in_body"):
        path = folder / f"{name}_{approach}.yaml"
        path.write_text(f"robot: talos\nmotion: {{file: {name}.npz}}\n"
                        f"limits: {{torque_scale: {TORQUE_SCALE}}}\napproach: {approach}\n"
                        "stream: {collision: true}\nplots: false\nanimation: false\n"
                        f"output: out_{name}_{approach}\n")
        code, report = run(load_config(path), echo=lambda line: None)
        assert code == 0 and report["limits_at_1kHz"]["complete"], \
            report["limits_at_1kHz"]["failures"]
        result = Result.load(folder / f"out_{name}_{approach}" / "trajectory.npz")
        errors[name] = tracking_after(result, motion)
    check = verify(result, 1000.0, meshes=True)
    assert check.passed and check.complete, check.failures()
    first = result.spline.evaluate(np.array([result.spline.start_time]))[0]
    r = robot("talos")
    assert Evaluator(r, default_model("talos")).clearances(first[None]).min() >= 0.0
    gravity = pin.computeGeneralizedGravity(r.model, r.data, first)
    assert np.all(np.abs(gravity) <= TORQUE_SCALE * r.torque_limit * 1.01)
    assert errors["in_body"] <= 1.2 * errors["clip"], errors
    assert bspline.rms_error(result.spline, motion.times, motion.angles) < 1.0


def test_a_robot_spec_file_runs_like_the_bundled_robot(tmp_path):
    """`robot: my_talos.yaml` (Talos' spec as a user's file, relative to the config): the
    same trajectory as `robot: talos`, recorded with the spec's path, re-checked from the
    result file alone (the verifier loads the spec again) and PASSing."""
    from test_robot import spec_file

    (tmp_path / "robots").mkdir()
    spec_file(tmp_path / "robots")
    results = {}
    for name, robot_key in (("bundled", "talos"), ("file", "robots/my_talos.yaml")):
        (tmp_path / f"{name}.yaml").write_text(
            f"robot: {robot_key}\nmotion: {{bvh: bundled, duration: 1.0}}\napproach: filter\n"
            f"plots: false\nanimation: false\noutput: {name}\n")
        code, report = run(load_config(tmp_path / f"{name}.yaml"), echo=lambda line: None)
        assert code == 0, report["limits_at_1kHz"]["failures"]
        results[name] = Result.load(tmp_path / name / "trajectory.npz")
    assert results["file"].robot == str(tmp_path / "robots/my_talos.yaml")
    np.testing.assert_allclose(results["file"].spline.control_points,
                               results["bundled"].spline.control_points, rtol=0, atol=1e-12)
    check = verify(results["file"])
    assert check.passed and check.complete


def test_the_optimization_s_default_objective_takes_the_performer_s_hands(tmp_path):
    """`splinemotion run`'s optimization minimizes objective (13) with w = 30 by default and
    says so in report.json; its hands (the report's own measure: forward kinematics against
    the performer's scaled hands) are nearer than with `weight: 0` (objective 12), whose
    joint error against the reference is the smaller one, both within every limit."""
    reports = {}
    for name, extra in (("default", ""), ("angles", "optimization: {weight: 0.0}\n")):
        (tmp_path / f"{name}.yaml").write_text(
            "robot: talos\nmotion: {bvh: bundled, duration: 1.5}\napproach: optimization\n"
            f"{extra}plots: false\nanimation: false\noutput: {name}\n")
        code, reports[name] = run(load_config(tmp_path / f"{name}.yaml"),
                                  echo=lambda line: None)
        assert code == 0, reports[name]["limits_at_1kHz"]["failures"]
    assert reports["default"]["optimization"]["objective"].startswith("(13)")
    assert " 30 x " in reports["default"]["optimization"]["objective"]
    assert reports["angles"]["optimization"]["objective"].startswith("(12)")
    hand = {name: max(e["rms"] for e in r["hand_error_m"].values())
            for name, r in reports.items()}
    joint = {name: r["tracking_error"]["rms"] for name, r in reports.items()}
    assert hand["default"] < hand["angles"] and joint["angles"] < joint["default"], (hand, joint)
