"""How close can any curve within the angle and velocity limits track a clip? A lower bound.

    python bench/bench_tracking.py [--clips DIR] [--robot talos] [--rates 20 40 80]

Issue 3 asks the optimization to track within 1.3x the RMS angle error of the fit that only
clips to the angle limits. Without torque and collision the problem separates per joint and
is convex: least squares on a uniform cubic B-spline with the angle within its limits and
the velocity within 1.005 x its limit at every 1 kHz sample (what ``splinemotion verify``
checks). Its optimum is a lower bound on the RMS error of every curve of that rate that
passes the verifier's angle and velocity checks, whatever its torque and collision: the
torque and self-collision limits only add constraints. Solved with IPOPT to 1e-10 per joint.
Prints, per clip, the clip-only fit's RMS error and the bound with its ratio to it; with
``--collision`` also the optimizer's result within the angle, velocity and self-collision
limits (the default capsule model; no torque): a local optimum, not a bound, but what
staying clear of the robot's own body costs the tracking on that clip.
"""

from __future__ import annotations

import argparse
import platform
from pathlib import Path

import casadi as ca
import numpy as np

from splinemotion import bspline
from splinemotion.bvh import load_clip
from splinemotion.collision import default_model
from splinemotion.optimization import OptimizationSettings, optimize
from splinemotion.result import Result
from splinemotion.retarget import retarget
from splinemotion.robot import load_robot
from splinemotion.verify import clip_only_fit, sample_times, verify

ROOT = Path(__file__).resolve().parents[1]
VELOCITY_TOLERANCE = 1.005  # the verifier's


def lower_bound(robot, times, angles, rate: float) -> float:
    """The RMS error of the best curve whose angle and velocity pass at 1 kHz (see module)."""
    fit = bspline.decompose_redundant(times, angles, rate)
    count = fit.control_points.shape[0]
    dense = sample_times(fit, 1000.0)
    samples = bspline.collocation_matrix(times, fit.start_time, fit.knot_period, count)
    rows = [bspline.collocation_matrix(dense, fit.start_time, fit.knot_period, count, d)
            for d in (0, 1)]
    x, goal = ca.SX.sym("x", count), ca.SX.sym("goal", len(times))
    fitted = ca.mtimes(ca.DM(samples.toarray()), x)
    solver = ca.nlpsol("bound", "ipopt", {
        "x": x, "p": goal, "f": ca.sumsqr(fitted - goal),
        "g": ca.mtimes(ca.DM(np.vstack([r.toarray() for r in rows])), x)},
        {"ipopt.print_level": 0, "print_time": False, "ipopt.tol": 1e-10, "ipopt.sb": "yes"})
    squared = 0.0
    for j in range(robot.n_joints):
        low, high = robot.position_lower[j] - 1e-6, robot.position_upper[j] + 1e-6
        speed = VELOCITY_TOLERANCE * robot.velocity_limit[j]
        out = solver(x0=np.clip(fit.control_points[:, j], low, high), p=angles[:, j],
                     lbg=np.r_[np.full(len(dense), low), np.full(len(dense), -speed)],
                     ubg=np.r_[np.full(len(dense), high), np.full(len(dense), speed)])
        if not solver.stats()["success"]:
            raise RuntimeError(f"joint {robot.joint_names[j]}: {solver.stats()['return_status']}")
        squared += float(out["f"])
    return float(np.sqrt(squared / angles.size))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clips", default=str(ROOT.parent / "shared/data/mocap"))
    parser.add_argument("--robot", default="talos")
    parser.add_argument("--rates", type=float, nargs="+", default=[20.0, 40.0, 80.0])
    parser.add_argument("--collision", action="store_true",
                        help="also optimize within angle, velocity and collision (no torque)")
    args = parser.parse_args()
    robot = load_robot(args.robot)
    print(f"{args.robot}, {robot.n_joints} joints; {platform.processor() or platform.machine()}")
    model = default_model(args.robot) if args.collision else None
    extra = (["collision-free optimum at 20 cp/s: RMS rad (ratio)", "its capsules m"]
             if args.collision else [])
    print("| clip | clip-only fit RMS rad (20 cp/s) | "
          + " | ".join([f"bound at {r:g} cp/s: RMS rad (ratio)" for r in args.rates] + extra)
          + " |")
    print("|---|---|" + "---|" * (len(args.rates) + len(extra)))
    for path in sorted(Path(args.clips).glob("*.bvh")):
        motion = retarget(load_clip(str(path)), robot)
        fit = clip_only_fit(motion.times, motion.angles, robot.position_lower,
                            robot.position_upper, 20.0)
        reference = bspline.rms_error(fit, motion.times, motion.angles)
        bounds = [lower_bound(robot, motion.times, motion.angles, r) for r in args.rates]
        cells = [f"{b:.4f} ({b / reference:.3f})" for b in bounds]
        if model is not None:
            spline, report = optimize(robot, motion.times, motion.angles,
                                      OptimizationSettings(torque=False), collision=model)
            error = bspline.rms_error(spline, motion.times, motion.angles)
            clear = verify(Result.from_robot(robot, spline, motion.times, motion.angles,
                                             collision_model=model), 1000.0).summary()[
                "min_capsule_clearance"]
            cells += [f"{error:.4f} ({error / reference:.3f})"
                      + ("" if report.success else f" {report.status}"), f"{clear:.4f}"]
        print(f"| {path.stem} | {reference:.4f} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
