"""The ``splinemotion`` command line: ``retarget``, ``decompose``, ``run``, ``stream``, ``plot``,
``animate``, ``view``, ``verify``.

User mistakes print one line ``splinemotion: error: ...`` and exit 2 before any work; a
verification that finds a limit exceeded exits 1, one that could not check every limit 3.
SIGINT / SIGTERM end a command with exit 130 and no output written (every output is staged
and renamed into place at the end, see ``splinemotion.output``); a closed stdout ends it
quietly (exit 141, as a SIGPIPE would).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

from splinemotion import bspline
from splinemotion.bvh import DEFAULT_CLIP, load_clip
from splinemotion.errors import SplinemotionError, UserError
from splinemotion.output import Transaction, atomic_write_json, atomic_write_text, check_target
from splinemotion.result import Result
from splinemotion.retarget import MODES, RetargetedMotion, retarget
from splinemotion.robot import BUILT_IN_ROBOTS, load_robot
from splinemotion.skeleton import BUILT_IN, SkeletonMap
from splinemotion.validation import CONTROL_RATE, SAMPLE_RATE, Range, at_least, option
from splinemotion.verify import Tolerances, fidelity_table, verify

START = option(at_least(0.0, 1e6, "s"))
DURATION = option(Range(0.0, 1e6, unit="s"))
SCALE = option(Range(0.0, 100.0))


@contextlib.contextmanager
def about(path: str | Path):
    """Errors inside the block name ``path`` (the file they come from)."""
    try:
        yield
    except UserError as exc:
        if str(path) in str(exc):
            raise
        raise UserError(f"{path}: {exc}") from None


def cmd_retarget(args: argparse.Namespace) -> int:
    with Transaction() as out:
        staged = out.file(args.output)
        motion = load_clip(args.bvh, args.start, args.duration, args.keep_first_frame)
        robot = load_robot(args.robot, joints=args.joints)
        started = time.perf_counter()
        result = retarget(motion, robot, mode=args.mode, skeleton=skeleton_of(args))
        elapsed = time.perf_counter() - started
        result.save(staged)
    stats = result.stats
    print(f"retargeted {motion.n_frames} frames of {motion.path} (skeleton map "
          f"{stats['skeleton_map']}) to {robot.spec.name} "
          f"({robot.n_joints} joints, {args.mode} reference) in {elapsed:.2f} s "
          f"({stats['frame_ms_median']:.2f} ms per frame, median) -> {args.output}")
    print(f"continuity: largest joint step {stats['max_joint_step']:.3f} rad/frame, "
          f"performer's largest step {stats['max_human_step']:.3f} rad/frame; arm direction "
          f"error {stats['arm_direction_error_rms_deg']:.2f} deg RMS")
    return 0


def cmd_decompose(args: argparse.Namespace) -> int:
    output = Path(args.output)
    with Transaction() as out:
        staged = out.file(output), out.file(output.with_name("report.json"))
        spline, rate, error = _decompose(args, *staged)
    print(f"{args.method} decomposition at {rate:g} control points/s: "
          f"{spline.control_points.shape[0]} control points, max error "
          f"{error.max():.4f} rad -> {output}")
    return 0


def _decompose(args: argparse.Namespace, result_path: Path, report_path: Path):
    motion = RetargetedMotion.load(args.motion)
    with about(args.motion):
        robot = load_robot(motion.robot, joints=motion.joint_names,
                           velocity_scale=args.velocity_scale, torque_scale=args.torque_scale,
                           allow_looser=args.allow_looser, acceleration=args.acceleration)
    started = time.perf_counter()
    rate = args.rate
    if args.threshold is not None:
        rate = bspline.choose_rate(motion.times, motion.angles, args.threshold,
                                   method=args.method, joint_names=motion.joint_names)
    spline = bspline.DECOMPOSITIONS[args.method](motion.times, motion.angles, rate)
    elapsed = time.perf_counter() - started
    result = Result.of_motion(robot, spline, motion)
    error = bspline.tracking_error(spline, motion.times, motion.angles)
    report = {
        "approach": "decomposition",
        "settings": {"method": args.method, "rate": rate, "threshold": args.threshold,
                     "velocity_scale": args.velocity_scale, "torque_scale": args.torque_scale,
                     "motion": str(args.motion)},
        "guarantee": "none: a plain decomposition enforces no limit",
        "control_points": int(spline.control_points.shape[0]),
        "knot_period": spline.knot_period,
        "tracking_error": {"rms": float(np.sqrt((error**2).mean())), "max": float(error.max()),
                           "per_joint_max": dict(zip(robot.joint_names, error.max(0).tolist()))},
        "timings": {"decompose_s": elapsed},
        "limits_at_1kHz": verify(result, 1000.0).summary(),
    }
    result.save(result_path)
    atomic_write_json(report_path, report)
    return spline, rate, error


def cmd_run(args: argparse.Namespace) -> int:
    from splinemotion.config import load_config
    from splinemotion.runs import run

    code, _ = run(load_config(args.config))
    return code


def cmd_stream(args: argparse.Namespace) -> int:
    with Transaction() as out:
        commands = None if args.commands == "-" else out.file(args.commands)
        result_path = out.file(args.result)
        report = _stream(args, commands, result_path,
                         out.file(Path(args.result).with_name("stream_report.json")))
    steps = report["step_ms"]
    print(f"streamed {report['frames']} frames -> {report['control_points']} control points "
          f"({args.limiter} limiter): {steps['p50']:.3f} ms p50, {steps['p99']:.3f} ms p99 "
          f"per control point; segments final {report['segment_lag_s']['max'] * 1e3:.1f} ms "
          f"after they end; {report['relaxed_steps']} relaxed"
          + (f", {report['fallback_steps']} on the previous plan" if args.limiter == "horizon"
             else "") + f"; result {args.result}",
          file=sys.stderr)
    return 0


def _stream(args: argparse.Namespace, commands: Path | None, result_path: Path,
            report_path: Path) -> dict:
    from splinemotion.collision import default_model
    from splinemotion.realtime import Stream, StreamSettings, uniform_frame_period

    if args.input and args.input.endswith(".npz"):
        if args.skeleton_map is not None:
            raise UserError(f"--skeleton-map reads a BVH clip; {args.input} was retargeted "
                            "already")
        motion = RetargetedMotion.load(args.input)
        with about(args.input):
            robot = load_robot(motion.robot, joints=motion.joint_names,
                               velocity_scale=args.velocity_scale,
                               torque_scale=args.torque_scale, allow_looser=args.allow_looser,
                               acceleration=args.acceleration)
    else:  # the clip is retargeted (per-frame IK) first, then its frames are streamed
        robot = load_robot(args.robot, velocity_scale=args.velocity_scale,
                           torque_scale=args.torque_scale, allow_looser=args.allow_looser,
                           acceleration=args.acceleration)
        motion = retarget(load_clip(args.input, args.start, args.duration,
                                    args.keep_first_frame), robot, mode=args.mode,
                          skeleton=skeleton_of(args))
    settings = StreamSettings(rate=args.rate, drive_rate=args.drive_rate, limiter=args.limiter,
                              decomposition=args.decomposition,
                              velocity_check=args.velocity_check, latency=args.latency)
    collision = default_model(robot.spec.source) if args.collision == "default" else None
    stream = Stream(robot, settings, collision, uniform_frame_period(motion.times))
    names = robot.joint_names
    header = ",".join(["time", "final_at"] + [f"{kind}:{n}" for kind in ("q", "v", "a")
                                              for n in names])

    def write(handle) -> None:
        handle.write(header + "\n")
        began, first = time.monotonic(), motion.times[0]
        for t, q in zip(motion.times, motion.angles):
            if args.pace == "realtime":
                time.sleep(max(0.0, began + (t - first) - time.monotonic()))
            write_commands(handle, stream.push(t, q))
        write_commands(handle, stream.finish())

    if commands is None:
        write(sys.stdout)
        sys.stdout.flush()
    else:
        atomic_write_text(commands, write)
    result = Result.of_motion(robot, stream.spline, motion, collision)
    result.save(result_path)
    report = {"frames": len(motion.times), **stream.report()}
    atomic_write_json(report_path, report)
    return report


def write_commands(handle, commands) -> None:
    """One CSV line per command: time, final_at, angles, velocities, accelerations."""
    table = np.column_stack([commands.times, commands.final_at, commands.angles,
                             commands.velocities, commands.accelerations])
    if len(table):
        np.savetxt(handle, table, fmt="%.9g", delimiter=",")


def cmd_batch(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from splinemotion.batch import BatchSettings, batch

    settings = BatchSettings(tuple(args.robots) if args.robots else None, args.workers,
                             args.scheduler, args.task_timeout, args.meshes, args.force)
    bar = tqdm(unit="task", disable=args.no_progress, file=sys.stderr, dynamic_ncols=True)

    def progress(done: int, failed: int, running: int, total: int) -> None:
        bar.total = total
        bar.n = done
        bar.set_postfix(failed=failed, running=running, refresh=False)
        bar.refresh()

    try:
        code, rows = batch(args.config, args.clips, args.output, settings, progress)
    finally:
        bar.close()
    counts = Counter(row["status"] for row in rows)
    print(f"{counts.get('passed', 0)} of {len(rows)} tasks passed -> "
          f"{Path(args.output) / 'summary.csv'}")
    for status in sorted(set(counts) - {"passed"}):
        print(f"  {counts[status]} {status}: " + ", ".join(
            f"{r['robot']}/{r['clip']}" for r in rows if r["status"] == status)[:200])
    return code


def cmd_plot(args: argparse.Namespace) -> int:
    from splinemotion.plot import plot_result

    folder = check_target(Path(args.output) if args.output
                          else Path(args.result).parent / "figures", folder=True)
    result = Result.load(args.result)
    with about(args.result):
        paths = plot_result(result, folder, tuple(args.format))
    for path in paths:
        print(path)
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from splinemotion.export import DEFAULT_NAMES, sample, write

    output = None if args.output == "-" else Path(args.output or Path(args.result).with_name(
        DEFAULT_NAMES[args.format]))
    with Transaction() as out:
        staged = None if output is None else out.file(output)  # (checked before any work)
        result = Result.load(args.result)
        with about(args.result):
            samples = sample(result, args.rate)
        if staged is None:
            write(samples, args.format, sys.stdout)
            return 0
        with open(staged, "w") as handle:
            write(samples, args.format, handle)
    print(f"{output}: {len(samples.time)} samples at {args.rate:g} Hz of "
          f"{len(samples.joint_names)} joints ({args.format})")
    return 0


def cmd_animate(args: argparse.Namespace) -> int:
    from splinemotion.animate import animate, animation_format, default_name

    output = Path(args.output) if args.output else Path(args.result).with_name(default_name())
    with Transaction() as out:
        staged = out.file(output)
        animation_format(output)  # (named by its path, not the staged one's)
        result = Result.load(args.result)
        with about(args.result):
            animate(result, staged, args.fps, args.max_seconds)
    print(output)
    return 0


def cmd_view(args: argparse.Namespace) -> int:
    from splinemotion.view import play

    result = Result.load(args.result)
    with about(args.result):
        shown = play(result, args.fps, args.loops, open_browser=not args.no_browser)
    print(f"played {shown} frames of {args.result}")
    return 0


def cmd_verify(args: argparse.Namespace) -> int:
    result = Result.load(args.result)
    tolerances = Tolerances(args.angle_tolerance, args.velocity_tolerance,
                            args.torque_tolerance, acceleration=args.acceleration_tolerance)
    with about(args.result):
        check = verify(result, args.rate, args.meshes, tolerances)
    print(f"{args.result}: {result.robot}, {len(result.joint_names)} joints, "
          f"{result.spline.start_time:.3f}..{result.spline.end_time:.3f} s")
    print(fidelity_table(result))  # (the verdict last: the table ends with PASS or FAIL)
    print(check.table())
    return 0 if check.passed and check.complete else 1 if not check.passed else 3


class _Parser(argparse.ArgumentParser):
    """argparse with its errors as the one line every other mistake gets (no usage block)."""

    def error(self, message: str):
        print(f"splinemotion: error: {message} (see {self.prog} --help)", file=sys.stderr)
        sys.exit(2)


def parser() -> argparse.ArgumentParser:
    main = _Parser(
        prog="splinemotion",
        description="Turn captured human motion into humanoid upper-body B-spline trajectories "
                    "that respect joint angle, velocity, torque and self-collision limits.")
    commands = main.add_subparsers(dest="command", required=True, metavar="COMMAND")

    sub = commands.add_parser("retarget", help="BVH clip -> reference joint angles "
                              "(motion.npz): feasible (within the limits) or raw Theta(n)")
    sub.add_argument("bvh", nargs="?", help=f"BVH file (default: the bundled {DEFAULT_CLIP})")
    sub.add_argument("--robot", default="talos", help=ROBOT_HELP)
    sub.add_argument("--joints", nargs="+", help="controlled joints (default: upper body)")
    sub.add_argument("--start", type=START, default=0.0, help="excerpt start (s)")
    sub.add_argument("--duration", type=DURATION,
                     help="excerpt length (s; default: to the end)")
    sub.add_argument("--keep-first-frame", action="store_true",
                     help="keep a leading reference pose (CMU clips start with one)")
    add_reference_arguments(sub)
    sub.add_argument("-o", "--output", default="out/motion.npz")
    sub.set_defaults(run=cmd_retarget)

    sub = commands.add_parser("decompose", help="motion.npz -> plain B-spline decomposition "
                              "(trajectory.npz, no limits enforced)")
    sub.add_argument("motion", help="motion.npz written by 'retarget'")
    sub.add_argument("--method", default="redundant", choices=sorted(bspline.DECOMPOSITIONS))
    sub.add_argument("--rate", type=option(CONTROL_RATE), default=20.0,
                     help="control points per second (default 20, as in the paper)")
    sub.add_argument("--threshold", type=option(Range(0.0, 10.0, unit="rad")),
                     help="instead of --rate, the lowest rate whose error detector (eq. 11) "
                     "finds no sample more than this many rad off")
    add_scale_arguments(sub)
    sub.add_argument("-o", "--output", default="out/trajectory.npz")
    sub.set_defaults(run=cmd_decompose)

    sub = commands.add_parser("run", help="run a YAML configuration (robot, motion, limits, "
                              "approach) -> trajectory.npz + report.json; exit 1 when a "
                              "limit is not met")
    sub.add_argument("config", help="YAML file, see configs/")
    sub.set_defaults(run=cmd_run)

    sub = commands.add_parser("stream", help="the real-time approach: frames pushed one by one "
                              "through the online limits; commands as CSV, the final curve as "
                              "trajectory.npz")
    sub.add_argument("input", nargs="?", help="BVH clip (retargeted first, then streamed frame "
                     "by frame) or a motion.npz from 'retarget' (default: the bundled "
                     f"{DEFAULT_CLIP})")
    sub.add_argument("--robot", default="talos", help="for a BVH input: " + ROBOT_HELP)
    sub.add_argument("--start", type=START, default=0.0, help="BVH excerpt start (s)")
    sub.add_argument("--duration", type=DURATION, help="BVH excerpt length (s)")
    sub.add_argument("--keep-first-frame", action="store_true")
    add_reference_arguments(sub)
    stream_defaults = _stream_defaults()
    sub.add_argument("--limiter", default=stream_defaults.limiter,
                     choices=["paper", "eq19", "joint", "horizon"],
                     help="paper: angle, collision, velocity; eq19: + the paper's torque limit; "
                     "joint: one QP over all joints with torque (default); horizon: each "
                     "point from a checked plan that comes to rest (tracks closer where "
                     "torque binds, several times slower per point)")
    sub.add_argument("--latency", type=option(at_least(0.0, 2.0, "s")),
                     default=stream_defaults.latency,
                     help="s of frames held back for the horizon limiter to plan with")
    sub.add_argument("--rate", type=option(CONTROL_RATE), default=stream_defaults.rate,
                     help="control points per second")
    sub.add_argument("--drive-rate", type=option(SAMPLE_RATE),
                     default=stream_defaults.drive_rate,
                     help="commands per second")
    sub.add_argument("--decomposition", default=stream_defaults.decomposition,
                     choices=["redundant", "two_redundant"], help="Fig. 9 or Fig. 10")
    sub.add_argument("--velocity-check", default=stream_defaults.velocity_check,
                     choices=["hull", "knots"], help="hull: for all t; knots: eq. 3")
    sub.add_argument("--collision", default="none", choices=["none", "default"],
                     help="the robot's default capsule model (slow), or none")
    add_scale_arguments(sub)
    sub.add_argument("--pace", default="fast", choices=["fast", "realtime"],
                     help="push frames as fast as possible or at their own times")
    sub.add_argument("--commands", default="-", help="CSV file for the commands (- : stdout)")
    sub.add_argument("--result", default="out/stream/trajectory.npz",
                     help="the final curve, for 'verify' and 'plot'")
    sub.set_defaults(run=cmd_stream)

    sub = commands.add_parser("batch", help="a library of clips (x robots) on Dask: one "
                              "verified run per task into OUT/<robot>/<clip>/, a summary, "
                              "resumable")
    sub.add_argument("config", help="run config (its motion is replaced per clip)")
    sub.add_argument("clips", nargs="+", help="BVH files, folders, glob patterns or manifests "
                     "(one clip a line: path [start [duration [robot]]])")
    sub.add_argument("-o", "--output", required=True, help="folder for the tasks and summary")
    sub.add_argument("--robots", nargs="+", help="run every clip on each (default: the "
                     "config's robot): " + ROBOT_HELP)
    sub.add_argument("--workers", type=option(at_least(1, 4096), int),
                     help="local worker processes (default: one per core)")
    sub.add_argument("--scheduler", help="address of a running Dask scheduler "
                     "(tcp://HOST:8786) instead of local workers")
    sub.add_argument("--task-timeout", type=option(Range(0.0, 1e6, unit="s")),
                     help="seconds a task may take (its worker is restarted after)")
    sub.add_argument("--meshes", action="store_true", help="also verify on the meshes")
    sub.add_argument("--force", action="store_true", help="redo tasks already done")
    sub.add_argument("--no-progress", action="store_true", help="no progress bar")
    sub.set_defaults(run=cmd_batch)

    sub = commands.add_parser("export", help="a trajectory.npz sampled for a controller: "
                              "time, position, velocity, acceleration, torque (pinocchio.rnea) "
                              "per joint as CSV, JSON or a ROS 2 JointTrajectory (YAML)")
    sub.add_argument("result", help="trajectory.npz")
    sub.add_argument("--format", default="csv", choices=["csv", "json", "ros2"])
    sub.add_argument("--rate", type=option(SAMPLE_RATE), default=500.0,
                     help="samples per second (both ends of the curve included)")
    sub.add_argument("-o", "--output", help="file, - for stdout (default beside the result: "
                     "trajectory.csv, trajectory.json, joint_trajectory.yaml)")
    sub.set_defaults(run=cmd_export)

    sub = commands.add_parser("plot", help="figures of a trajectory.npz: angle, velocity, "
                              "torque per joint (original red, generated blue, limits "
                              "black) and a summary page")
    sub.add_argument("result", help="trajectory.npz")
    sub.add_argument("-o", "--output", help="folder (default: figures/ beside the result)")
    sub.add_argument("--format", nargs="+", default=["png"], choices=["png", "pdf", "svg"])
    sub.set_defaults(run=cmd_plot)

    sub = commands.add_parser("animate", help="MP4 (when ffmpeg is found) or GIF of a "
                              "trajectory.npz: the performer's skeleton beside the robot's "
                              "meshes executing it, joints at a limit in orange")
    sub.add_argument("result", help="trajectory.npz")
    sub.add_argument("-o", "--output", help=".mp4 or .gif file (default: animation.mp4 beside "
                     "it, animation.gif when no ffmpeg is found)")
    sub.add_argument("--fps", type=option(Range(0.0, 120.0, unit="frames/s")), default=15.0)
    sub.add_argument("--max-seconds", type=option(Range(0.0, 3600.0, unit="s")), default=20.0,
                     help="at most this much of the motion (default 20 s)")
    sub.set_defaults(run=cmd_animate)

    sub = commands.add_parser("view", help="play a trajectory.npz in the browser (meshcat, the "
                              "URDF's meshes) beside the retargeted motion it tracks; needs "
                              "pip install 'splinemotion[view]'")
    sub.add_argument("result", help="trajectory.npz")
    sub.add_argument("--fps", type=option(Range(0.0, 120.0, unit="frames/s")), default=30.0)
    sub.add_argument("--loops", type=option(at_least(1, 1000), int), default=3,
                     help="times to play it")
    sub.add_argument("--no-browser", action="store_true",
                     help="do not open a browser tab (the URL is printed)")
    sub.set_defaults(run=cmd_view)

    sub = commands.add_parser("verify", help="re-check a trajectory.npz densely; exit 1 when "
                              "a limit is exceeded")
    sub.add_argument("result", help="trajectory.npz")
    sub.add_argument("--rate", type=option(SAMPLE_RATE), default=1000.0,
                     help="samples per second")
    sub.add_argument("--meshes", action="store_true",
                     help="also check self-collision on the URDF collision meshes")
    defaults = Tolerances()
    sub.add_argument("--angle-tolerance", type=option(Tolerances.RANGES["angle"]),
                     default=defaults.angle,
                     help=f"rad beyond the limits (default {defaults.angle:g})")
    sub.add_argument("--velocity-tolerance", type=option(Tolerances.RANGES["velocity"]),
                     default=defaults.velocity,
                     help=f"ratio to the limit (default {defaults.velocity:g})")
    sub.add_argument("--torque-tolerance", type=option(Tolerances.RANGES["torque"]),
                     default=defaults.torque,
                     help=f"ratio to the limit (default {defaults.torque:g})")
    sub.add_argument("--acceleration-tolerance",
                     type=option(Tolerances.RANGES["acceleration"]),
                     default=defaults.acceleration,
                     help=f"ratio to the limit, where a joint has one (default "
                          f"{defaults.acceleration:g})")
    sub.set_defaults(run=cmd_verify)
    return main


def add_scale_arguments(sub: argparse.ArgumentParser) -> None:
    sub.add_argument("--velocity-scale", type=SCALE, default=1.0,
                     help="multiplies the velocity limits (> 1 needs --allow-looser)")
    sub.add_argument("--torque-scale", type=SCALE, default=1.0,
                     help="multiplies the torque limits (> 1 needs --allow-looser)")
    sub.add_argument("--acceleration", type=option(Range(0.0, 1e6, unit="rad/s^2")),
                     help="acceleration limit (rad/s^2) of every joint the robot spec leaves "
                          "without (default: none)")
    sub.add_argument("--allow-looser", action="store_true",
                     help="allow limits looser than the URDF's (recorded in the result)")


ROBOT_HELP = (f"{', '.join(BUILT_IN_ROBOTS)} or a robot spec YAML file (see README, "
              "Your robot)")


def add_reference_arguments(sub: argparse.ArgumentParser) -> None:
    """How a BVH clip becomes the reference: --mode and --skeleton-map."""
    sub.add_argument("--mode", default="feasible", choices=MODES,
                     help="feasible: per frame the posture nearest the performer's within the "
                     "angle limits and the capsule model (default); raw: the paper's Theta(n), "
                     "outside the robot's range where the performer is")
    sub.add_argument("--skeleton-map", help="which BVH joints are the hips, chest, arms...: "
                     f"one of {', '.join(BUILT_IN)} or a YAML file (default: the built-in map "
                     "that fits the joint names)")


def skeleton_of(args: argparse.Namespace) -> SkeletonMap | None:
    return None if args.skeleton_map is None else SkeletonMap.load(args.skeleton_map)


def _stream_defaults():
    from splinemotion.realtime import StreamSettings

    return StreamSettings()


def _terminate(signum, frame):
    raise KeyboardInterrupt  # SIGTERM ends a command as Ctrl-C does: staged outputs removed


def main(argv: list[str] | None = None) -> int:
    try:
        previous = signal.signal(signal.SIGTERM, _terminate)
    except ValueError:  # not the main thread: the caller handles signals
        previous = None
    try:
        args = parser().parse_args(argv)
        return args.run(args)
    except SplinemotionError as exc:
        print(f"splinemotion: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("splinemotion: interrupted; nothing written (earlier outputs are intact)",
              file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader of stdout went away: stop quietly
        with contextlib.suppress(OSError, ValueError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except OSError as exc:  # the machine's, not the input's: disk full, device gone, ...
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"splinemotion: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except MemoryError:
        print("splinemotion: error: out of memory (a shorter excerpt or a lower rate needs "
              "less)", file=sys.stderr)
        return 2
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
