"""Optimization approach speed on Talos (18 joints), CMU clips of about 5, 10 and 30 s.

    python bench/bench_optimize.py [--clips DIR] [--torque-scale 0.5] [--durations 5 10 30]
                                   [--no-collision] [--solvers ipopt interior coarse]
                                   [--mode feasible|raw] [--weight W]
    python bench/bench_optimize.py --drake [--durations 5 10 30] [--solvers interior]
                                   [--repeats 5]

The 30 s motion is CMU 05_02, 05_05, 05_10 and 05_01 retargeted (``--mode``: the feasible
reference by default, as ``splinemotion run``; ``raw``: the paper's angles, the earlier
sessions' figures) and played one after the other. All four limits and the objective as
``splinemotion run`` solves them: angle, velocity, torque and the default capsule model's
contacts (``--no-collision``: without the contacts), objective (13) with the default w
(``--weight 0``: objective 12). Each backend (``optimization.solver``) side by side on the
same motion: wall time, iterations, time in function evaluations and (interior point) in
linear algebra, re-check rounds, RMS tracking error, the worst hand's RMS distance from the
performer's (cm), the 1 kHz verifier's worst ratios (capsules: the least clearance) and the
speed-up over IPOPT. Each runs through ``hierarchy.refine`` as ``splinemotion run`` does (one
row per backend: the solves' rounds, iterations and times summed).

With ``--drake`` (pip ``drake``, the bench extra): the kinematic-only problem (objective 12,
angle bounds, velocity bounds for all t, no torque, no collision) solved by ``optimize`` with
``torque: false`` and by Drake's ``KinematicTrajectoryOptimization`` (a clamped cubic B-spline
with as many control points, duration fixed, the same least-squares cost as a QP) with
Clarabel, side by side with the time ratio: each the fastest of ``--repeats`` solves (ours:
the whole ``optimize`` call, problem built; Drake's: ``Solve`` alone, its program built
before the clock starts).
"""

from __future__ import annotations

import argparse
import platform
import time
from functools import partial
from pathlib import Path

import numpy as np

from splinemotion import bspline
from splinemotion.bvh import load_clip
from splinemotion.collision import default_model
from splinemotion.hierarchy import HierarchySettings, refine
from splinemotion.optimization import OptimizationSettings, optimize
from splinemotion.result import Result
from splinemotion.retarget import retarget
from splinemotion.robot import load_robot
from splinemotion.verify import hand_errors, verify

ROOT = Path(__file__).resolve().parents[1]
ORDER = ("cmu_05_02", "cmu_05_05", "cmu_05_10", "cmu_05_01")
#: the backends compared: ``optimization`` and ``hierarchy`` settings (``interior``: one solve
#: at the rate; ``coarse``: the interior point's default, a solve at half the rate first)
BACKENDS = {"ipopt": ({"solver": "ipopt"}, {}),
            "interior": ({"solver": "interior"}, {"coarse_levels": 0}),
            "exact": ({"solver": "interior", "interior_contacts": "exact"}, {"coarse_levels": 0}),
            "coarse": ({"solver": "interior"}, {"coarse_levels": 1})}


def motion_of(robot, clips: Path, duration: float, mode: str = "raw"):
    """The first ``duration`` seconds of the clips in ORDER retargeted (``mode``), played back
    to back: times (N,), angles (N, J), the hand frames and their targets (N, H, 3)."""
    times, angles, hands, offset = [], [], [], 0.0
    for name in ORDER:
        motion = retarget(load_clip(str(clips / f"{name}.bvh")), robot, mode=mode)
        keep = motion.times + offset <= duration + 1e-9
        times.append(motion.times[keep] + offset)
        angles.append(motion.angles[keep])
        hands.append(motion.hand_positions[keep])
        offset = times[-1][-1] + motion.times[1]
        if offset >= duration:
            break
    return (np.concatenate(times), np.concatenate(angles), motion.hand_frames,
            np.concatenate(hands))


def fastest(call, repeats: int):
    """The fastest wall time (s) of ``repeats`` calls of ``call`` and the last one's result."""
    walls = []
    for _ in range(repeats):
        started = time.perf_counter()
        result = call()
        walls.append(time.perf_counter() - started)
    return min(walls), result


def drake_kinematic(robot, times, angles, control_points: int, repeats: int = 1):
    """Drake's KinematicTrajectoryOptimization on the kinematic-only problem; returns the
    fastest of ``repeats`` solves' wall time, success and the RMS tracking error of its
    curve."""
    from pydrake.planning import KinematicTrajectoryOptimization
    from pydrake.solvers import ClarabelSolver
    from scipy.interpolate import BSpline

    duration = times[-1] - times[0]
    trajopt = KinematicTrajectoryOptimization(robot.n_joints, control_points, 4, duration)
    prog = trajopt.get_mutable_prog()
    trajopt.AddDurationConstraint(duration, duration)
    trajopt.AddPositionBounds(robot.position_lower, robot.position_upper)
    trajopt.AddVelocityBounds(-robot.velocity_limit, robot.velocity_limit)
    s = (times - times[0]) / duration
    knots = np.array(trajopt.basis().knots())
    design = BSpline.design_matrix(np.clip(s, 0.0, 1.0 - 1e-12), knots, 3).toarray()
    points = trajopt.control_points()  # (J, K) decision variables
    gram = 2.0 * design.T @ design
    for j in range(robot.n_joints):  # |B p_j - theta_j|^2 as a convex quadratic cost
        prog.AddQuadraticCost(gram, -2.0 * design.T @ angles[:, j], angles[:, j] @ angles[:, j],
                              points[j, :], is_convex=True)
    wall, result = fastest(lambda: ClarabelSolver().Solve(prog), repeats)
    curve = trajopt.ReconstructTrajectory(result)
    values = np.array([curve.value(t - times[0]).ravel() for t in times])
    return wall, result.is_success(), float(np.sqrt(((values - angles) ** 2).mean()))


def compare_with_drake(robot, clips: Path, durations, solver: str, repeats: int) -> None:
    print(f"{'motion s':>9}{'ours s':>9}{'status':>18}{'RMS rad':>9}{'Drake s':>9}{'ok':>4}"
          f"{'RMS rad':>9}{'ours/Drake':>11}")
    settings = OptimizationSettings(torque=False, **BACKENDS[solver][0])
    for duration in durations:
        times, angles, _, _ = motion_of(robot, clips, duration)
        ours, (spline, report) = fastest(partial(optimize, robot, times, angles, settings),
                                         repeats)
        error = np.sqrt(((spline.evaluate(times) - angles) ** 2).mean())
        drake_s, ok, drake_error = drake_kinematic(robot, times, angles,
                                                   spline.control_points.shape[0], repeats)
        print(f"{times[-1] - times[0]:>9.2f}{ours:>9.3f}{report.status[:17]:>18}{error:>9.4f}"
              f"{drake_s:>9.3f}{'yes' if ok else 'no':>4}{drake_error:>9.4f}"
              f"{ours / drake_s:>11.2f}", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clips", default=str(ROOT / "data/mocap"))
    parser.add_argument("--torque-scale", type=float, default=0.5)
    parser.add_argument("--durations", type=float, nargs="+", default=[5.0, 10.0, 30.0])
    parser.add_argument("--solvers", nargs="+", default=["ipopt", "interior", "coarse"],
                        choices=sorted(BACKENDS))
    parser.add_argument("--drake", action="store_true",
                        help="the kinematic-only problem, side by side with Drake")
    parser.add_argument("--repeats", type=int, default=5,
                        help="--drake: each side the fastest of this many solves")
    parser.add_argument("--no-collision", action="store_true",
                        help="without the capsule model's contact constraints")
    parser.add_argument("--mode", default="feasible", choices=["feasible", "raw"],
                        help="the reference (splinemotion run's default: feasible)")
    parser.add_argument("--weight", type=float, default=OptimizationSettings().weight,
                        help="w of objective (13) (the default's; 0: objective 12)")
    args = parser.parse_args()
    robot = load_robot("talos", torque_scale=args.torque_scale)
    if args.drake:
        print(f"machine: {platform.machine()}, 2 cores; python {platform.python_version()}; "
              f"kinematic-only problem (no torque, no collision); solver {args.solvers[0]}; "
              f"fastest of {args.repeats}")
        compare_with_drake(robot, Path(args.clips), args.durations, args.solvers[0],
                           args.repeats)
        return
    collision = None if args.no_collision else default_model("talos")
    print(f"machine: {platform.machine()}, 2 cores; python {platform.python_version()}; "
          f"torque x {args.torque_scale}; collision {'off' if collision is None else 'on'}; "
          f"{args.mode} reference, w = {args.weight:g}; settings: {OptimizationSettings()}")
    print(f"{'motion s':>9}{'solver':>11}{'wall s':>8}{'rounds':>7}{'iters':>6}{'f-eval s':>9}"
          f"{'lin-alg s':>10}{'RMS rad':>9}{'hand cm':>8}{'status':>26}{'vel x':>7}{'torque x':>9}"
          f"{'capsules m':>11}{'vs IPOPT':>9}")
    for duration in args.durations:
        times, angles, hand_frames, hand_positions = motion_of(robot, Path(args.clips),
                                                               duration, args.mode)
        walls = {}
        for solver in args.solvers:
            started = time.perf_counter()
            optimization, hierarchy = BACKENDS[solver]
            spline, report, solves = refine(robot, times, angles,
                                            OptimizationSettings(**optimization,
                                                                 weight=args.weight),
                                            HierarchySettings(**hierarchy), collision=collision,
                                            hand_frames=hand_frames,
                                            hand_positions=hand_positions)
            wall = walls[solver] = time.perf_counter() - started
            result = Result.from_robot(robot, spline, times, angles, hand_frames,
                                       hand_positions, collision_model=collision)
            s = verify(result, 1000.0).summary()
            hand = max(e["rms"] for e in hand_errors(result).values())
            clearance = s.get("min_capsule_clearance")
            speedup = (f"{walls['ipopt'] / wall:.1f}x" if "ipopt" in walls
                       and solver != "ipopt" else "-")
            print(f"{times[-1] - times[0]:>9.2f}{solver:>11}{wall:>8.2f}"
                  f"{sum(r['rounds'] for r in solves):>7d}"
                  f"{sum(r['iterations'] for r in solves):>6d}"
                  f"{sum(r['function_evaluations_s'] for r in solves):>9.2f}"
                  f"{sum(r['linear_algebra_s'] for r in solves):>10.2f}"
                  f"{bspline.rms_error(spline, times, angles):>9.4f}{100 * hand:>8.1f}"
                  f"{report.status[:25]:>26}{s['worst_velocity_ratio']:>7.3f}"
                  f"{s['worst_torque_ratio']:>9.3f}"
                  f"{'-' if clearance is None else f'{clearance:.4f}':>11}{speedup:>9}",
                  flush=True)


if __name__ == "__main__":
    main()
