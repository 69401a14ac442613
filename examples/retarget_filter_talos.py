"""Retarget a BVH clip to Talos and filter it into its limits (Section 3), then re-check it.

    python examples/retarget_filter_talos.py [CLIP.bvh] [--seconds 3] [-o trajectory.npz]

The clip defaults to the bundled CMU 05_01; the result is a ``trajectory.npz`` that
``splinemotion verify``, ``plot``, ``animate`` and ``export`` read.
"""

import argparse

from splinemotion.bvh import load_clip
from splinemotion.collision import default_model
from splinemotion.filtering import FilterSettings, filter_motion
from splinemotion.result import Result
from splinemotion.retarget import retarget
from splinemotion.robot import load_robot
from splinemotion.verify import verify

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("clip", nargs="?", help="BVH file (default: the bundled clip)")
parser.add_argument("--seconds", type=float, default=3.0, help="excerpt length")
parser.add_argument("-o", "--output", default="trajectory.npz")
args = parser.parse_args()

robot = load_robot("talos")  # or a robot spec: load_robot("robots/tiago_dual.yaml")
collision = default_model(robot.spec.source)  # capsules fitted to the collision meshes
motion = retarget(load_clip(args.clip, 0.0, args.seconds), robot)  # the feasible reference
spline, report = filter_motion(motion.times, motion.angles, robot, collision, FilterSettings())
result = Result.of_motion(robot, spline, motion, collision)
result.save(args.output)

check = verify(result, rate=1000.0)  # angle, velocity, torque, capsules at 1 kHz
print(f"{args.output}: {spline.control_points.shape[0]} control points, "
      f"filtered in {report.timings['total_s']:.2f} s")
print(check.table())
raise SystemExit(0 if check.passed and check.complete else 1)
