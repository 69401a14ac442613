"""How close to the dancer do the approaches stay, with the raw and the feasible reference?

    python bench/bench_tracking.py [--clips DIR] [--robots talos romeo g1] [--torque 1 0.5]
        [--approaches filter filter-reference stream stream-horizon optimization
         optimization-ipopt optimization-interior] [--modes raw feasible]
        [--meshes] [--weight W]
    python bench/bench_tracking.py bound [--clips DIR] [--robot talos] [--rates 20 40 80]
        [--collision]
    python bench/bench_tracking.py reference [--clips DIR] [--robots talos romeo g1]
        [--torque 1 0.5] [--modes raw feasible]
    python bench/bench_tracking.py hands [--clips DIR] [--robots talos romeo g1]
        [--torque 1 0.5] [--weights 30 1e4]

The default table (issue 16): for every clip, robot, torque scale and reference mode, the
reference's own retargeting time (ms per frame, median) and, per approach run through
``splinemotion run``'s code with its defaults, the worst hand RMS (cm, from the performer's
scaled hand positions), the worst arm-direction RMS (deg, against the performer's segment
directions), the joint RMS against the reference the approach tracked, the time, and whether
the 1 kHz re-check (``--meshes``: and the collision meshes) passes. Then, per approach and
mode, the largest hand RMS over the grid and how many runs passed. ``filter-reference`` is
the filter with ``filter.preview: false`` (the sweep of the reference itself, the baseline);
``optimization-ipopt`` and ``optimization-interior`` the optimization with that
``optimization.solver``; ``stream-horizon`` the stream with ``stream.limiter: horizon`` and
``stream.latency: 0.2``.

``reference``: the reference on its own, per clip, robot, torque scale (the gravity rows)
and mode: retargeting time per frame (median and 99th percentile, the first frame left
out), the worst hand's RMS and largest distance (cm) from Pos(n), the worst arm segment's
RMS direction error (deg), the largest joint step over the performer's largest step, the
least capsule clearance over the frames (mm, the robot's default model) and the largest
excursion past an angle limit (rad).

``bound``: how close can any curve within the angle and velocity limits track a clip?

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

``hands``: how close to the performer's hands do the robot's limits let the hands come?
Per clip, robot and torque scale, the optimization of objective (13) from the feasible
reference (``splinemotion run``'s, 20 control points per second) at each w of ``--weights``
(a large w: the hands all but alone in the objective), with the angle and velocity limits
only, then with the torque limits too (no collision, which only adds constraints): the worst
hand's RMS distance (cm) from the performer's scaled hands at the clip's frames, and the
solve's status. Local optima of a nonconvex problem (forward kinematics), not proofs: what a
curve within those limits reached when the hands were all it was asked for.
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import casadi as ca
import numpy as np
import pinocchio as pin

from splinemotion import bspline
from splinemotion.bvh import load_clip
from splinemotion.collision import Evaluator, default_model
from splinemotion.config import LimitSettings, MotionSource, RunConfig
from splinemotion.optimization import OptimizationSettings, optimize
from splinemotion.result import Result
from splinemotion.retarget import retarget
from splinemotion.robot import load_robot
from splinemotion.runs import run
from splinemotion.verify import clip_only_fit, hand_errors, sample_times, verify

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


def reference_table(args: argparse.Namespace) -> None:
    """The issue-16 table (see module)."""
    print(f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores; "
          f"verify {'with meshes' if args.meshes else 'at 1 kHz'}; optimization w = "
          f"{args.weight:g}")
    print("| clip | robot | torque | reference | retarget ms/frame | "
          + " | ".join(f"{a}: hand cm / arm deg / joint rad / s / check" for a in args.approaches)
          + " |")
    print("|---|---|---|---|---|" + "---|" * len(args.approaches))
    worst: dict[tuple[str, str], list[float]] = {}
    passed: dict[tuple[str, str], list[bool]] = {}
    with tempfile.TemporaryDirectory() as folder:
        for path in sorted(Path(args.clips).glob("*.bvh")):
            for robot_name in args.robots:
                for scale in args.torque:
                    robot = load_robot(robot_name, torque_scale=scale)
                    clip = load_clip(str(path))
                    for mode in args.modes:
                        motion = retarget(clip, robot, mode=mode)
                        motion_file = Path(folder) / "motion.npz"
                        motion.save(motion_file)
                        cells = []
                        for approach in args.approaches:
                            config = RunConfig(str(path), robot_name, MotionSource(
                                file=str(motion_file)), str(Path(folder) / approach),
                                approach=approach.split("-")[0],
                                limits=LimitSettings(torque_scale=scale),
                                plots=False, animation=False)
                            config.filter.preview = approach != "filter-reference"
                            if approach.startswith("optimization-"):  # a named backend
                                config.optimization = replace(  # its own defaults too
                                    config.optimization, solver=approach.split("-", 1)[1],
                                    torque_points=None)
                            if approach.startswith("stream"):
                                config.stream.collision = True
                            if approach == "stream-horizon":  # 0.2 s held back
                                config.stream = replace(config.stream, limiter="horizon",
                                                        latency=0.2)
                            config.optimization.weight = args.weight
                            tick = time.perf_counter()
                            code, report = run(config, echo=lambda *_: None)
                            elapsed = time.perf_counter() - tick
                            ok = code == 0
                            if args.meshes and ok:
                                result = Result.load(Path(config.output) / "trajectory.npz")
                                ok = verify(result, 1000.0, meshes=True).passed
                            hand = max(e["rms"] for e in report["hand_error_m"].values())
                            arm = max(e["rms"] for e in
                                      report["arm_direction_error_deg"].values())
                            worst.setdefault((approach, mode), []).append(hand)
                            passed.setdefault((approach, mode), []).append(ok)
                            cells.append(f"{100 * hand:.1f} / {arm:.1f} / "
                                         f"{report['tracking_error']['rms']:.3f} / "
                                         f"{elapsed:.1f} / {'PASS' if ok else 'FAIL'}")
                        print(f"| {path.stem} | {robot_name} | {scale:g} | {mode} | "
                              f"{motion.stats['frame_ms_median']:.2f} | "
                              + " | ".join(cells) + " |", flush=True)
    print()
    print("| approach | reference | worst hand RMS cm over the grid | median | runs passed |")
    print("|---|---|---|---|---|")
    for (approach, mode), hands in worst.items():
        print(f"| {approach} | {mode} | {100 * max(hands):.1f} | "
              f"{100 * float(np.median(hands)):.1f} | "
              f"{sum(passed[approach, mode])}/{len(hands)} |")


def retarget_table(args: argparse.Namespace) -> None:
    """The reference on its own (see module)."""
    print(f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores")
    print("| clip | robot | torque | reference | ms/frame median / p99 | hand RMS / max cm | "
          "arm RMS deg | step / performer's | least clearance mm | past angle limit rad |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for path in sorted(Path(args.clips).glob("*.bvh")):
        clip = load_clip(str(path))
        for robot_name in args.robots:
            model = default_model(robot_name)
            for scale in args.torque:
                robot = load_robot(robot_name, torque_scale=scale)
                evaluator = Evaluator(robot, model)
                for mode in args.modes:
                    motion = retarget(clip, robot, mode=mode)
                    hands = [robot.frame_id(f) for f in motion.hand_frames]
                    where = np.zeros_like(motion.hand_positions)
                    for n, q in enumerate(motion.angles):
                        pin.framesForwardKinematics(robot.model, robot.data, q)
                        where[n] = [robot.data.oMf[f].translation for f in hands]
                    distance = np.linalg.norm(where - motion.hand_positions, axis=2)
                    past = np.maximum(motion.angles - robot.position_upper,
                                      robot.position_lower - motion.angles).max()
                    stats = motion.stats
                    print(f"| {path.stem} | {robot_name} | {scale:g} | {mode} | "
                          f"{stats['frame_ms_median']:.2f} / {stats['frame_ms_p99']:.2f} | "
                          f"{100 * np.sqrt((distance ** 2).mean(axis=0)).max():.1f} / "
                          f"{100 * distance.max():.1f} | "
                          f"{stats['arm_direction_error_rms_deg']:.1f} | "
                          f"{stats['max_joint_step'] / stats['max_human_step']:.2f} | "
                          f"{1e3 * evaluator.clearances(motion.angles).min():.1f} | "
                          f"{max(past, 0.0):.3f} |", flush=True)


def bound_table(args: argparse.Namespace) -> None:
    """How close can any curve within the angle and velocity limits track a clip?"""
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
        motion = retarget(load_clip(str(path)), robot, mode="raw")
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


def hands_table(args: argparse.Namespace) -> None:
    """The hands the limits allow (see module)."""
    print(f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores")
    columns = [f"{limits}, w = {w:g}" for limits in ("angle + velocity", "+ torque")
               for w in args.weights]
    print("| clip | robot | torque | " + " | ".join(f"{c}: hand cm" for c in columns) + " |")
    print("|---|---|---|" + "---|" * len(columns))
    for path in sorted(Path(args.clips).glob("*.bvh")):
        clip = load_clip(str(path))
        for robot_name in args.robots:
            for scale in args.torque:
                robot = load_robot(robot_name, torque_scale=scale)
                motion = retarget(clip, robot, mode="feasible")
                cells = []
                for torque in (False, True):
                    for w in args.weights:
                        spline, report = optimize(
                            robot, motion.times, motion.angles,
                            OptimizationSettings(torque=torque, weight=w, hand_stride=1),
                            hand_frames=motion.hand_frames,
                            hand_positions=motion.hand_positions)
                        result = Result.from_robot(robot, spline, motion.times, motion.angles,
                                                   motion.hand_frames, motion.hand_positions)
                        cm = 100.0 * max(e["rms"] for e in hand_errors(result).values())
                        cells.append(f"{cm:.1f}" + ("" if report.success
                                                    else f" ({report.status})"))
                print(f"| {path.stem} | {robot_name} | {scale:g} | " + " | ".join(cells)
                      + " |", flush=True)


def main() -> None:
    # the clips, robots and torque scales every table but ``bound`` runs over
    grid = argparse.ArgumentParser(add_help=False)
    grid.add_argument("--clips", default=str(ROOT / "data/mocap"))
    grid.add_argument("--robots", nargs="+", default=["talos", "romeo", "g1"])
    grid.add_argument("--torque", type=float, nargs="+", default=[1.0, 0.5])
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0], parents=[grid])
    parser.add_argument("--approaches", nargs="+", default=["filter", "stream", "optimization"])
    parser.add_argument("--modes", nargs="+", default=["raw", "feasible"])
    parser.add_argument("--meshes", action="store_true")
    parser.add_argument("--weight", type=float, default=OptimizationSettings().weight,
                        help="the optimization's w of objective (13) (default: the run's)")
    parser.set_defaults(table=reference_table)
    commands = parser.add_subparsers()
    bound = commands.add_parser("bound", help="the angle+velocity lower bound (raw reference)")
    bound.add_argument("--clips", default=str(ROOT / "data/mocap"))
    bound.add_argument("--robot", default="talos")
    bound.add_argument("--rates", type=float, nargs="+", default=[20.0, 40.0, 80.0])
    bound.add_argument("--collision", action="store_true",
                       help="also optimize within angle, velocity and collision (no torque)")
    bound.set_defaults(table=bound_table)
    reference = commands.add_parser("reference", help="the reference on its own",
                                    parents=[grid])
    reference.add_argument("--modes", nargs="+", default=["raw", "feasible"])
    reference.set_defaults(table=retarget_table)
    hands = commands.add_parser("hands", help="the hands the limits allow (hand term first)",
                                parents=[grid])
    hands.add_argument("--weights", type=float, nargs="+", default=[30.0, 1e4])
    hands.set_defaults(table=hands_table)
    args = parser.parse_args()
    args.table(args)


if __name__ == "__main__":
    main()
