"""Real-time approach: compute per control point, tracking and limits, against Ruckig.

    python bench/bench_realtime.py [--clips DIR] [--torque-scale 1.0] [--no-collision]
                                   [--repeats 3] [--horizon]

For every CMU clip on Talos (18 joints), the retargeted frames are pushed one by one through
each limiter (``paper``, ``eq19``, ``joint``, ``joint`` without its stopping-continuation
look-ahead, and ``joint`` with the default capsule model; with ``--horizon`` also the
``horizon`` limiter with the capsule model and 0.2 s of frames held back),
and through Ruckig (pip ``ruckig``, the bench extra) enforcing the same velocity limits on the
same stream: the target is each incoming frame (clipped to the angle limits), with its
finite-difference velocity, and Ruckig is stepped at the drive rate. Prints per control point
compute time (p50, p99, max), RMS tracking error against the input at the same instant, the
1 kHz worst velocity and torque ratios and angle excess, then the measured output delays of
the two decompositions (Figs. 9 and 10).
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
from splinemotion.realtime import StreamSettings, stream_motion
from splinemotion.result import Result
from splinemotion.retarget import retarget
from splinemotion.robot import load_robot
from splinemotion.verify import torques, verify

ROOT = Path(__file__).resolve().parents[1]
DRIVE_RATE = 200.0
HORIZON_LATENCY = 0.2  # s of frames the horizon limiter plans with


def ruckig_stream(robot, times, angles, control_period):
    """Ruckig following the frames at the drive rate; returns (times, q, qd, qdd) and the
    compute time of each control period (the drive steps it contains, plus the targets)."""
    from ruckig import InputParameter, OutputParameter, Ruckig

    J, dt = robot.n_joints, 1.0 / DRIVE_RATE
    otg, inp, out = Ruckig(J, dt), InputParameter(J), OutputParameter(J)
    # no acceleration or jerk limit in the URDF: full speed within one control period,
    # and full acceleration within a tenth of it
    acceleration = robot.velocity_limit / control_period
    inp.max_velocity, inp.max_acceleration = robot.velocity_limit, acceleration
    inp.max_jerk = acceleration * 10.0 / control_period
    target = np.clip(angles, robot.position_lower, robot.position_upper)
    velocity = np.clip(np.gradient(target, times, axis=0), -robot.velocity_limit,
                       robot.velocity_limit)
    inp.current_position = target[0]
    drive = np.arange(times[0], times[-1] + 1e-9, dt)
    frame = np.searchsorted(times, drive, side="right") - 1  # latest frame at each step
    states, spent, period_start, period_spent = [], [], times[0], 0.0
    for n, t in enumerate(drive):
        tick = time.perf_counter()
        inp.target_position, inp.target_velocity = target[frame[n]], velocity[frame[n]]
        otg.update(inp, out)
        out.pass_to_input(inp)
        period_spent += time.perf_counter() - tick
        states.append((out.new_position, out.new_velocity, out.new_acceleration))
        if t - period_start >= control_period - 1e-9:
            spent.append(period_spent)
            period_start, period_spent = t, 0.0
    q, v, a = (np.array([s[k] for s in states]) for k in range(3))
    return drive, q, v, a, np.array(spent)


def row(name, clip, spent, error, velocity, torque, angle, note=""):
    ms = np.asarray(spent) * 1e3
    print(f"| {clip} | {name} | {np.percentile(ms, 50):.3f} | {np.percentile(ms, 99):.3f} | "
          f"{ms.max():.3f} | {error:.4f} | {velocity:.3f} | {torque:.3f} | {angle:.1e} | "
          f"{note} |", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clips", default=str(ROOT / "data/mocap"))
    parser.add_argument("--torque-scale", type=float, default=1.0)
    parser.add_argument("--no-collision", action="store_true")
    parser.add_argument("--repeats", type=int, default=3,
                        help="runs per stream; the one with the lowest p99 is reported")
    parser.add_argument("--horizon", action="store_true",
                        help="the horizon limiter too (with the capsule model, 0.2 s latency)")
    args = parser.parse_args()
    robot = load_robot("talos", torque_scale=args.torque_scale)
    model = None if args.no_collision else default_model("talos")
    print(f"machine: {platform.processor() or platform.machine()}, python "
          f"{platform.python_version()}; Talos, torque x {args.torque_scale}, 20 control "
          f"points/s, drive {DRIVE_RATE:g} Hz\n")
    print("| clip | limiter | p50 ms | p99 ms | max ms | RMS err rad | vel x | torque x | "
          "angle exc | notes |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    limiters = [("paper", None, True), ("eq19", None, True), ("joint", None, True),
                ("joint", None, False)]
    if model is not None:
        limiters.append(("joint", model, True))
    if args.horizon:
        limiters.append(("horizon", model, True))
    clips = sorted(Path(args.clips).glob("*.bvh"))
    motions = {clip.stem: retarget(load_clip(str(clip)), load_robot("talos"), mode="raw")
               for clip in clips}
    # each (deterministic) stream several times, in rounds over every clip and limiter so the
    # runs of one stream are seconds apart: the machine's noise only adds time (and comes in
    # bursts), so the run with the lowest p99 is reported
    best = {}
    for _ in range(args.repeats):
        for name, motion in motions.items():
            for key in limiters:
                limiter, collision, look_ahead = key
                settings = StreamSettings(limiter=limiter, look_ahead=look_ahead,
                                          latency=HORIZON_LATENCY if limiter == "horizon"
                                          else 0.0)
                stream = stream_motion(robot, motion.times, motion.angles, settings,
                                       collision)[0]
                p99 = np.percentile(stream.status.step_seconds, 99)
                if (name, key) not in best or p99 < best[name, key][0]:
                    best[name, key] = (p99, stream)
    for clip in clips:
        times, angles = motions[clip.stem].times, motions[clip.stem].angles
        for key in limiters:
            limiter, collision, look_ahead = key
            stream = best[clip.stem, key][1]
            spline = stream.spline
            result = Result.from_robot(robot, spline, times, angles, collision_model=collision)
            summary = verify(result, 1000.0).summary()
            inside = times <= spline.end_time
            error = np.sqrt(((spline.evaluate(times[inside]) - angles[inside]) ** 2).mean())
            note = (f"{len(stream.status.relaxed)} relaxed, start "
                    f"{1e3 * stream.status.start_seconds:.1f} ms")
            if limiter == "horizon":
                note += (f", {len(stream.status.fallbacks)} on the previous plan, "
                         f"{HORIZON_LATENCY:g} s latency")
            if collision is not None:
                note += f", capsules {summary['min_capsule_clearance']:.3f} m"
            name = limiter + ("" if look_ahead else ", no look-ahead") + (
                " + collision" if collision else "")
            row(name, clip.stem,
                stream.status.step_seconds, error, summary["worst_velocity_ratio"],
                summary["worst_torque_ratio"], summary["worst_angle_excess"], note)
        drive, q, v, a, spent = ruckig_stream(robot, times, angles, stream.knot_period)
        reference = bspline.resample(times, angles, drive)
        tau = np.abs(torques(robot.model, q, v, a)) / robot.torque_limit
        angle = np.maximum(q - robot.position_upper, robot.position_lower - q).max()
        row("ruckig (velocity)", clip.stem, spent, np.sqrt(((q - reference) ** 2).mean()),
            (np.abs(v) / robot.velocity_limit).max(), tau.max(), max(angle, 0.0),
            f"{1e6 * spent.mean() / (DRIVE_RATE * stream.knot_period):.1f} us per update")

    print("\nOutput delay (clip " + clips[0].stem + ", joint limiter):\n")
    print("| decomposition | segment final after its end (ms) | curve shift vs input (ms) |")
    print("|---|---|---|")
    motion = motions[clips[0].stem]
    for decomposition in ("redundant", "two_redundant"):
        stream, _ = stream_motion(robot, motion.times, motion.angles,
                                  StreamSettings(decomposition=decomposition))
        lags = np.array(stream.status.segment_lags) * 1e3
        frame = motion.times[1] - motion.times[0]
        inside = (motion.times > 0.5) & (motion.times < stream.spline.end_time - 0.5)
        shifts = np.arange(0.0, 2.5 * stream.knot_period, frame)
        errors = [np.abs(stream.spline.evaluate(motion.times[inside] + s)
                         - motion.angles[inside]).mean() for s in shifts]
        print(f"| {decomposition} | {lags.min():.1f} .. {lags.max():.1f} | "
              f"{1e3 * shifts[int(np.argmin(errors))]:.1f} |")


if __name__ == "__main__":
    main()
