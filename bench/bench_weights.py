"""A sweep of w (objective 13) on one clip: each w solved cold against ``weights.sweep_weights``
(each solve from the previous one's curve and rows), side by side in one run.

    python bench/bench_weights.py [--clip data/mocap/cmu_05_02.bvh] [--robot talos]
                                  [--weights 0 3 10 30 100] [--solver interior]
                                  [--torque-scale 1.0]

All four limits (angle, velocity, torque, the robot's default capsule model), the feasible
reference, ``optimize`` defaults with the chosen solver. Per w: wall time, lazy rounds,
iterations, joint RMS against the reference, the hands' mean RMS distance from the
performer's (cm) and the 1 kHz re-check with the capsules; then the totals.
"""

from __future__ import annotations

import argparse
import platform
import time
from pathlib import Path

import numpy as np

from splinemotion import bspline
from splinemotion.bvh import load_clip
from splinemotion.collision import default_model
from splinemotion.optimization import OptimizationSettings, optimize
from splinemotion.result import Result
from splinemotion.retarget import retarget
from splinemotion.robot import load_robot
from splinemotion.verify import hand_errors, verify
from splinemotion.weights import WeightRun, sweep_weights

ROOT = Path(__file__).resolve().parents[1]


def row(robot, motion, collision, run: WeightRun) -> str:
    result = Result.from_robot(robot, run.spline, motion.times, motion.angles,
                               motion.hand_frames, motion.hand_positions,
                               collision_model=collision)
    hands = 100 * float(np.mean([h["rms"] for h in hand_errors(result).values()]))
    check = "PASS" if verify(result, 1000.0).passed else "FAIL"
    rounds = run.report.rounds
    return (f"{run.seconds:7.2f}{len(rounds):4d}{sum(r['iterations'] for r in rounds):6d}"
            f"{bspline.rms_error(run.spline, motion.times, motion.angles):9.4f}"
            f"{hands:9.1f}{check:>6}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clip", default=str(ROOT / "data/mocap/cmu_05_02.bvh"))
    parser.add_argument("--robot", default="talos")
    parser.add_argument("--weights", type=float, nargs="+", default=[0.0, 3.0, 10.0, 30.0,
                                                                      100.0])
    parser.add_argument("--solver", default="interior", choices=["interior", "ipopt"])
    parser.add_argument("--torque-scale", type=float, default=1.0)
    args = parser.parse_args()
    robot = load_robot(args.robot, torque_scale=args.torque_scale)
    collision = default_model(args.robot)
    motion = retarget(load_clip(args.clip), robot)
    settings = OptimizationSettings(solver=args.solver)
    print(f"machine: {platform.machine()}, 2 cores; python {platform.python_version()}; "
          f"{Path(args.clip).name} ({motion.times[-1] - motion.times[0]:.2f} s), "
          f"{args.robot}, torque x {args.torque_scale}, solver {args.solver}, all four limits")
    started = time.perf_counter()
    swept = sweep_weights(robot, motion.times, motion.angles, args.weights,
                          motion.hand_frames, motion.hand_positions, settings, collision)
    swept_wall = time.perf_counter() - started
    cold = []
    for weight in args.weights:
        tick = time.perf_counter()
        spline, report = optimize(robot, motion.times, motion.angles,
                                  OptimizationSettings(solver=args.solver, weight=weight),
                                  motion.hand_frames, motion.hand_positions, collision)
        cold.append(WeightRun(weight, spline, report, time.perf_counter() - tick))
    head = f"{'s':>7}{'rnd':>4}{'iters':>6}{'RMS rad':>9}{'hand cm':>9}{'check':>6}"
    print(f"{'w':>7} | cold:{head} | sweep:{head}")
    for one, other in zip(cold, swept):
        print(f"{one.weight:7g} |      {row(robot, motion, collision, one)} |       "
              f"{row(robot, motion, collision, other)}")
    print(f"total   | cold {sum(r.seconds for r in cold):.1f} s | sweep {swept_wall:.1f} s")


if __name__ == "__main__":
    main()
