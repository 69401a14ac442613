"""The per-point limiter on a whole curve (``limit_curve``): the quick steps without the torque
stopping continuation, and the careful steps they fall back to, checked at 1 kHz."""

import numpy as np

from conftest import clip_path
from splinemotion import bspline
from splinemotion.bvh import load_clip
from splinemotion.collision import default_model
from splinemotion.limiter import Limiter, LimiterSettings, limit_curve
from splinemotion.result import Result
from splinemotion.retarget import retarget
from splinemotion.robot import load_robot
from splinemotion.verify import verify


def test_quick_steps_fall_back_to_careful_ones_and_every_limit_holds():
    """CMU 05_03 (1-3 s) at half Talos' torque, the raw reference (several times the torque
    limit): the limiter without the torque stopping continuation alone gets where no next
    point keeps the limits (it relaxes); with the careful limiter to fall back to, nothing is
    relaxed and the curve passes the 1 kHz verifier with the capsule model."""
    robot = load_robot("talos", torque_scale=0.5)
    model = default_model("talos")
    motion = retarget(load_clip(str(clip_path("cmu_05_03")), 1.0, 2.0), robot, mode="raw")
    fit = bspline.decompose_redundant(motion.times, motion.angles, 20.0)
    points = np.clip(fit.control_points, robot.position_lower, robot.position_upper)
    settings = LimiterSettings(torque_points=6)
    alone = Limiter(robot, fit.knot_period, LimiterSettings(torque_points=6,
                                                            torque_look_ahead=False), model)
    limit_curve(alone, points, start_time=fit.start_time)
    assert alone.relaxed and all(r["limit"] in ("torque", "collision", "torque/collision")
                                 for r in alone.relaxed)
    quick = Limiter(robot, fit.knot_period, LimiterSettings(torque_points=6,
                                                            torque_look_ahead=False), model)
    careful = Limiter(robot, fit.knot_period, settings, model)
    limited = limit_curve(quick, points, start_time=fit.start_time, careful=careful)
    assert quick.relaxed == [] and careful.relaxed == []
    assert limited.shape == points.shape
    spline = bspline.Spline(limited, fit.knot_period, fit.start_time)
    check = verify(Result.of_motion(robot, spline, motion, model), 1000.0)
    assert check.passed, check.summary()
