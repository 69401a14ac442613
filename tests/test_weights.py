"""A sweep of w: each solve warm from the previous one's curve and rows, every result
re-checked at 1 kHz with the capsule model."""

import numpy as np

from conftest import excerpt_motion, robot
from splinemotion import bspline
from splinemotion.collision import default_model
from splinemotion.optimization import OptimizationSettings, optimize
from splinemotion.result import Result
from splinemotion.verify import hand_errors, verify
from splinemotion.weights import sweep_weights


def test_a_sweep_starts_each_solve_from_the_last_and_keeps_every_limit():
    r = robot("talos")
    motion = excerpt_motion("talos", 1.5, mode="feasible")
    model = default_model("talos")
    settings = OptimizationSettings(solver="interior")
    runs = sweep_weights(r, motion.times, motion.angles, [0.0, 30.0], motion.hand_frames,
                         motion.hand_positions, settings, model)
    hands = []
    for run in runs:
        assert run.report.success, run.report.status
        result = Result.from_robot(r, run.spline, motion.times, motion.angles,
                                   motion.hand_frames, motion.hand_positions,
                                   collision_model=model)
        assert verify(result, 1000.0).passed
        hands.append(np.mean([h["rms"] for h in hand_errors(result).values()]))
    assert hands[1] < hands[0]  # w buys hand accuracy
    # the second solve began with every row the first one's rounds added
    first, second = runs[0].report, runs[1].report
    known = sum(len(at) for at in first.constraints.contacts.values())
    assert known > 0 and second.rounds[0]["contact_constraints"] >= known
    assert set(first.constraints.torque_times) <= set(second.constraints.torque_times)
    # and reached the cold solve's optimum (the same RMS to 1 %)
    cold, report = optimize(r, motion.times, motion.angles,
                            OptimizationSettings(solver="interior", weight=30.0),
                            motion.hand_frames, motion.hand_positions, model)
    assert report.success, report.status
    warm_rms = bspline.rms_error(runs[1].spline, motion.times, motion.angles)
    assert abs(warm_rms / bspline.rms_error(cold, motion.times, motion.angles) - 1) < 0.01
