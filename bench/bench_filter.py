"""Filtering approach speed and quality on the CMU clips (Talos, 18 joints).

    python bench/bench_filter.py [--clips DIR] [--torque-scale 0.5] [--collision]
                                 [--mode sweep|paper] [--reference raw|feasible]

Prints one markdown row per clip (the sweep: with and without ``filter.preview``, one after
the other): motion length, filter compute time, milliseconds of compute
per second of motion, points relaxed (sweep) or soft-limit passes (paper), the 1 kHz
verifier's worst angle excess and velocity / torque ratios, the capsule model's least
clearance (checked with or without the collision filter) and the RMS tracking error; then
Fig. 3 in numbers: the end-point error of the conventional and the redundant-point
decompositions of every clip.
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
from splinemotion.filtering import FilterSettings, filter_motion
from splinemotion.result import Result
from splinemotion.retarget import retarget
from splinemotion.robot import load_robot
from splinemotion.verify import verify

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clips", default=str(ROOT / "data/mocap"))
    parser.add_argument("--torque-scale", type=float, default=1.0)
    parser.add_argument("--collision", action="store_true")
    parser.add_argument("--mode", default="sweep", choices=("sweep", "paper"))
    parser.add_argument("--reference", default="raw", choices=("raw", "feasible"))
    args = parser.parse_args()
    robot = load_robot("talos", torque_scale=args.torque_scale)
    model = default_model("talos")
    print(f"machine: {platform.processor() or platform.machine()}, python "
          f"{platform.python_version()}; mode {args.mode}, torque x {args.torque_scale}, "
          f"collision filter {'on' if args.collision else 'off'}, {args.reference} reference\n")
    print("| clip | preview | motion s | filter s | ms per s | relaxed / passes | angle exc | "
          "vel x | torque x | capsules m | RMS err rad |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    ends = []
    for clip, preview in ((c, p) for c in sorted(Path(args.clips).glob("*.bvh"))
                          for p in ((True, False) if args.mode == "sweep" else (False,))):
        motion = retarget(load_clip(str(clip)), robot, mode=args.reference)
        started = time.perf_counter()
        spline, report = filter_motion(motion.times, motion.angles, robot,
                                       model if args.collision else None,
                                       FilterSettings(mode=args.mode, collision=args.collision,
                                                      preview=preview))
        elapsed = time.perf_counter() - started
        result = Result.from_robot(robot, spline, motion.times, motion.angles,
                                   collision_model=model)
        s = verify(result, 1000.0).summary()
        duration = motion.times[-1] - motion.times[0]
        inside = (motion.times >= spline.start_time) & (motion.times <= spline.end_time)
        error = np.sqrt(((spline.evaluate(motion.times[inside])
                          - motion.angles[inside]) ** 2).mean())
        count = len(report.relaxed) if args.mode == "sweep" else report.passes_run
        print(f"| {clip.stem} | {'on' if preview else 'off'} | {duration:.2f} | {elapsed:.3f} | "
              f"{1000 * elapsed / duration:.1f}"
              f" | {count} | {s['worst_angle_excess']:.1e} | {s['worst_velocity_ratio']:.3f} | "
              f"{s['worst_torque_ratio']:.3f} | {s['min_capsule_clearance']:.4f} | "
              f"{error:.3f} |", flush=True)
        if preview:
            continue
        ends.append((clip.stem, [bspline.tracking_error(
            bspline.DECOMPOSITIONS[method](motion.times, motion.angles, 20.0), motion.times,
            motion.angles)[[0, -1]].max() for method in ("conventional", "redundant")]))
    print("\nEnd-point error of the decomposition (Fig. 3), rad, worst joint at either end:\n")
    print("| clip | conventional | redundant points |\n|---|---|---|")
    for name, (conventional, redundant) in ends:
        print(f"| {name} | {conventional:.4f} | {redundant:.1e} |")


if __name__ == "__main__":
    main()
