"""Optimization approach speed on Talos (18 joints), CMU clips of about 5, 10 and 30 s.

    python bench/bench_optimize.py [--clips DIR] [--torque-scale 0.5] [--durations 5 10 30]

The 30 s motion is CMU 05_02, 05_05, 05_10 and 05_01 retargeted and played one after the
other. Prints wall time, IPOPT iterations, time in function evaluations (IPOPT's own
statistics), re-check rounds and the 1 kHz verifier's worst ratios.
"""

from __future__ import annotations

import argparse
import platform
import time
from pathlib import Path

import numpy as np

from splinemotion.bvh import load_clip
from splinemotion.optimization import OptimizationSettings, optimize
from splinemotion.result import Result
from splinemotion.retarget import retarget
from splinemotion.robot import load_robot
from splinemotion.verify import verify

ROOT = Path(__file__).resolve().parents[1]
ORDER = ("cmu_05_02", "cmu_05_05", "cmu_05_10", "cmu_05_01")


def motion_of(robot, clips: Path, duration: float):
    """The first ``duration`` seconds of the clips in ORDER, played back to back."""
    times, angles, offset = [], [], 0.0
    for name in ORDER:
        motion = retarget(load_clip(str(clips / f"{name}.bvh")), robot)
        keep = motion.times + offset <= duration + 1e-9
        times.append(motion.times[keep] + offset)
        angles.append(motion.angles[keep])
        offset = times[-1][-1] + motion.times[1]
        if offset >= duration:
            break
    return np.concatenate(times), np.concatenate(angles)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clips", default=str(ROOT.parent / "shared/data/mocap"))
    parser.add_argument("--torque-scale", type=float, default=0.5)
    parser.add_argument("--durations", type=float, nargs="+", default=[5.0, 10.0, 30.0])
    args = parser.parse_args()
    robot = load_robot("talos", torque_scale=args.torque_scale)
    print(f"machine: {platform.machine()}, 2 cores; python {platform.python_version()}; "
          f"torque x {args.torque_scale}; settings: {OptimizationSettings()}")
    print(f"{'motion s':>9}{'wall s':>9}{'rounds':>7}{'iters':>7}{'f-eval s':>10}"
          f"{'status':>26}{'vel x':>8}{'torque x':>10}")
    for duration in args.durations:
        times, angles = motion_of(robot, Path(args.clips), duration)
        started = time.perf_counter()
        spline, report = optimize(robot, times, angles)
        wall = time.perf_counter() - started
        s = verify(Result.from_robot(robot, spline, times, angles), 1000.0).summary()
        print(f"{times[-1] - times[0]:>9.2f}{wall:>9.1f}{len(report.rounds):>7d}"
              f"{sum(r['iterations'] for r in report.rounds):>7d}"
              f"{sum(r['function_evaluations_s'] for r in report.rounds):>10.1f}"
              f"{report.status[:25]:>26}{s['worst_velocity_ratio']:>8.3f}"
              f"{s['worst_torque_ratio']:>10.3f}", flush=True)


if __name__ == "__main__":
    main()
