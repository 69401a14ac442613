"""Optimize G1's motion (Section 4) with the hand term of objective (13): angles close to the
reference and hands close to the performer's scaled hand positions, weight w.

    python examples/optimize_hand_term_g1.py [--seconds 2] [--weight 20] [-o trajectory.npz]
"""

import argparse

from splinemotion.bspline import rms_error
from splinemotion.bvh import load_clip
from splinemotion.collision import default_model
from splinemotion.optimization import OptimizationSettings, optimize
from splinemotion.result import Result
from splinemotion.retarget import retarget
from splinemotion.robot import load_robot
from splinemotion.verify import hand_errors, verify

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--seconds", type=float, default=2.0)
parser.add_argument("--weight", type=float, default=20.0, help="w of objective (13)")
parser.add_argument("-o", "--output", default="trajectory.npz")
args = parser.parse_args()

robot = load_robot("g1")
collision = default_model("g1")
motion = retarget(load_clip(None, 0.0, args.seconds), robot)
settings = OptimizationSettings(weight=args.weight)  # solver: interior (default) or ipopt
spline, report = optimize(robot, motion.times, motion.angles, settings, motion.hand_frames,
                          motion.hand_positions, collision)
result = Result.of_motion(robot, spline, motion, collision)
result.save(args.output)

check = verify(result, rate=1000.0)
hands = hand_errors(result)
print(f"{report.status} in {report.timings['total_s']:.1f} s; hands "
      + ", ".join(f"{frame} {100 * e['rms']:.1f} cm RMS" for frame, e in hands.items()))
print(f"angle RMS to the reference: {rms_error(spline, motion.times, motion.angles):.3f} rad")
print("PASS" if check.passed and check.complete else "FAIL")
raise SystemExit(0 if check.passed and check.complete else 1)
