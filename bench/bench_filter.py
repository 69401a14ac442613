"""Filtering approach speed and quality on the CMU clips (Talos, 18 joints).

    python bench/bench_filter.py [--clips DIR] [--torque-scale 0.5] [--collision]

Prints one row per clip: motion length, filter compute time and its split, milliseconds of
compute per second of motion, and the 1 kHz verifier's worst ratios.
"""

from __future__ import annotations

import argparse
import platform
import time
from pathlib import Path

from splinemotion.bvh import load_clip
from splinemotion.collision import default_model
from splinemotion.filtering import FilterSettings, filter_motion
from splinemotion.result import Result
from splinemotion.retarget import retarget
from splinemotion.robot import load_robot
from splinemotion.verify import verify

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clips", default=str(ROOT.parent / "shared/data/mocap"))
    parser.add_argument("--torque-scale", type=float, default=1.0)
    parser.add_argument("--collision", action="store_true")
    args = parser.parse_args()
    robot = load_robot("talos", torque_scale=args.torque_scale)
    model = default_model("talos") if args.collision else None
    print(f"machine: {platform.processor() or platform.machine()}, python "
          f"{platform.python_version()}; torque x {args.torque_scale}, collision "
          f"{'on' if args.collision else 'off'}")
    print(f"{'clip':<11}{'motion s':>9}{'filter s':>10}{'ms per s':>10}{'vel+tq s':>10}"
          f"{'coll s':>8}{'passes':>8}{'angle exc':>11}{'vel x':>8}{'torque x':>10}"
          f"{'coll m':>9}")
    for clip in sorted(Path(args.clips).glob("*.bvh")):
        motion = retarget(load_clip(str(clip)), robot)
        started = time.perf_counter()
        spline, report = filter_motion(motion.times, motion.angles, robot, model,
                                       FilterSettings(collision=args.collision))
        elapsed = time.perf_counter() - started
        result = Result.from_robot(robot, spline, motion.times, motion.angles,
                                   collision_model=model)
        s = verify(result, 1000.0).summary()
        duration = motion.times[-1] - motion.times[0]
        collision = s.get("min_capsule_clearance")
        print(f"{clip.stem:<11}{duration:>9.2f}{elapsed:>10.3f}{1000 * elapsed / duration:>10.1f}"
              f"{report.timings.get('velocity_torque_s', 0):>10.3f}"
              f"{report.timings.get('collision_s', 0):>8.2f}{report.passes_run:>8d}"
              f"{s['worst_angle_excess']:>11.1e}{s['worst_velocity_ratio']:>8.3f}"
              f"{s['worst_torque_ratio']:>10.3f}"
              f"{'' if collision is None else f'{collision:.3f}':>9}")


if __name__ == "__main__":
    main()
