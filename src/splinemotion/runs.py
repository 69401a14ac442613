"""Executing a run configuration: motion -> approach -> trajectory.npz + report.json.

The run re-checks its own result with the verifier at 1 kHz and says honestly which limit is
not met, where and by how much; ``run`` returns 1 then (0 when every limit holds).
"""

from __future__ import annotations

import importlib
import time
from pathlib import Path
from typing import Any

import numpy as np

from splinemotion import bspline
from splinemotion.bvh import load_clip
from splinemotion.collision import CollisionModel, default_model
from splinemotion.config import RunConfig
from splinemotion.errors import UserError
from splinemotion.filtering import PREVIEW_TRUST, filter_motion
from splinemotion.hierarchy import refine
from splinemotion.optimization import OptimizationReport
from splinemotion.output import Transaction, atomic_write_json
from splinemotion.realtime import stream_motion
from splinemotion.result import Result
from splinemotion.retarget import RetargetedMotion, retarget
from splinemotion.robot import Robot, load_robot
from splinemotion.skeleton import SkeletonMap
from splinemotion.verify import against_clip_only, arm_direction_errors, hand_errors, verify


def load_motion(config: RunConfig, robot: Robot, collision: CollisionModel | None
                ) -> RetargetedMotion:
    """The run's reference: a motion.npz as it is, or the BVH clip retargeted in the
    config's mode (feasible: within the angle limits and ``collision``, default the robot's
    capsule model)."""
    source = config.motion
    if source.file is not None:
        motion = RetargetedMotion.load(source.file)
        if motion.robot != robot.spec.source or motion.joint_names != robot.joint_names:
            raise UserError(f"{source.file}: retargeted for {motion.robot} "
                            f"({len(motion.joint_names)} joints), the config asks for "
                            f"{robot.spec.name} ({robot.n_joints} joints): retarget again")
        return motion
    clip = load_clip(None if source.bvh == "bundled" else source.bvh, source.start,
                     source.duration, source.keep_first_frame)
    skeleton = None if source.skeleton_map is None else SkeletonMap.load(source.skeleton_map)
    return retarget(clip, robot, mode=config.retarget.mode, collision=collision,
                    feasible=config.retarget, skeleton=skeleton)


def run(config: RunConfig, echo=print) -> tuple[int, dict]:
    """Run ``config``; returns (exit code, report). The output folder is written as a
    whole (``output.Transaction``): locked from the start, staged beside it, renamed into
    place when everything is written; an error or interruption leaves the previous one."""
    _import_writers(config)
    with Transaction() as out:
        code, report = _run(config, out.folder(config.output), echo)
    return code, report


def _import_writers(config: RunConfig) -> None:
    """The figure and animation writers imported before any output is staged: a signal
    during the import of a C extension (matplotlib's ft2font) aborts Python (exit -6, CI
    of session 24: SIGTERM 0.5 s into a run's staging) instead of ending the run as an
    interruption (exit 130, the previous output intact)."""
    if config.plots:
        importlib.import_module("splinemotion.plot")
    if config.animation:
        importlib.import_module("splinemotion.animate")


def _run(config: RunConfig, output: Path, echo) -> tuple[int, dict]:
    started = time.perf_counter()
    try:
        robot = load_robot(config.robot, config.joints, config.limits.overrides,
                           config.limits.velocity_scale, config.limits.torque_scale,
                           allow_looser=config.limits.allow_looser,
                           acceleration=config.limits.acceleration)
        collision: CollisionModel | None = (
            config.collision if isinstance(config.collision, CollisionModel)
            else default_model(robot.spec.source) if config.collision == "default" else None)
        if collision is not None:
            collision.check_frames(robot)
        if config.approach == "filter":
            config.filter.check_robot(robot)
    except UserError as exc:
        raise UserError(f"{config.path}: {exc}") from None
    echo(f"[1/4] {robot.spec.name}: {robot.n_joints} joints, torque x "
         f"{config.limits.torque_scale:g}, velocity x {config.limits.velocity_scale:g}")
    motion = load_motion(config, robot, collision)
    retarget_s = time.perf_counter() - started
    echo(f"[2/4] motion: {len(motion.times)} samples over {motion.times[-1]:.2f} s, "
         f"{motion.mode} reference")
    tick = time.perf_counter()
    details: dict[str, Any]
    solved: OptimizationReport | None = None  # (the optimization's)
    if config.approach == "filter":
        spline, approach_report = filter_motion(motion.times, motion.angles, robot, collision,
                                                config.filter)
        details = {"rate": approach_report.rate,
                   "control_points": approach_report.control_points,
                   "passes": approach_report.passes_run,
                   "collision_rounds": approach_report.collision_rounds,
                   "unresolved_collision_periods": approach_report.unresolved_collisions,
                   "relaxed": approach_report.relaxed}
        preview = approach_report.preview
        if preview is not None:
            details["preview"] = {**vars(preview), "followed": approach_report.followed,
                                  "repairs": approach_report.repairs}
        summary = (f"{approach_report.control_points} control points, "
                   + (f"{len(approach_report.relaxed)} relaxed by the sweep"
                      if config.filter.mode == "sweep" else
                      f"{approach_report.passes_run} soft-limit passes, "
                      f"{approach_report.collision_rounds} critical-distance raises"))
        if preview is not None:
            summary += (f"; preview {preview.distance:.3f} rad from the reference, "
                        f"{preview.excess:+.3f} past its shares at most, "
                        + (f"followed ({approach_report.repairs} re-bent)"
                           if approach_report.followed else "not followed (past "
                           f"{PREVIEW_TRUST}: the reference itself swept)"))
        settings, holds, timings = vars(config.filter), approach_report.holds, \
            approach_report.timings
    elif config.approach == "stream":
        stream, _ = stream_motion(robot, motion.times, motion.angles, config.stream,
                                  collision if config.stream.collision else None)
        spline, details = stream.spline, stream.report()
        collision = stream.limiter.collision.model if stream.limiter.collision else None
        steps = details["step_ms"]
        summary = (f"{details['control_points']} control points, limiter "
                   f"{config.stream.limiter}: {steps['p50']:.3f} ms p50, {steps['p99']:.3f} ms "
                   f"p99 per control point, {details['relaxed_steps']} relaxed"
                   + (f", {details['fallback_steps']} on the previous plan"
                      if config.stream.limiter == "horizon" else ""))
        settings, holds, timings = vars(config.stream), stream.guarantees(), {}
        for event in details["relaxed"][:5]:
            echo(f"      relaxed at t={event['time']:.2f} s: {event['limit']} at "
                 f"{event['where']} ({event['excess']:.3f} over)")
    else:
        if not config.optimization.collision:
            collision = None
        spline, solved, levels = refine(
            robot, motion.times, motion.angles, config.optimization, config.hierarchy,
            hand_frames=motion.hand_frames, hand_positions=motion.hand_positions,
            collision=collision)
        details = {"status": solved.status, "success": solved.success,
                   "objective": solved.objective, "rounds": solved.rounds, "levels": levels,
                   "control_points": int(spline.control_points.shape[0])}
        for level in levels:
            marked = ("coarse start, every period re-solved at twice the rate"
                      if level["kind"] == "coarse"
                      else f"{level['marked_periods']} periods marked"
                      + (f", not solved ({level['status']}): the level before kept"
                         if level["kind"] == "marked, not kept" else ""))
            fallback = level["rounds_finished_by_ipopt"]
            echo(f"      level {level['level']}: {level['control_points']} control points, "
                 f"{marked}, RMS error {level['rms_error']:.4f} rad, "
                 f"{level['iterations']} iterations, {level['elapsed_s']:.1f} s"
                 + (f", {fallback} round(s) out of iterations finished by IPOPT"
                    if fallback else ""))
        summary = (f"objective {solved.objective}; "
                   f"{config.optimization.solver} {solved.status}, {len(levels)} solve(s), "
                   f"{sum(level['rounds'] for level in levels)} round(s), "
                   f"{sum(level['iterations'] for level in levels)} iterations")
        settings = {**vars(config.optimization), "hierarchy": vars(config.hierarchy)}
        holds, timings = solved.holds, solved.timings
    approach_s = time.perf_counter() - tick
    echo(f"[3/4] {config.approach}: {summary}, {approach_s:.2f} s")
    result = Result.of_motion(robot, spline, motion, collision)
    check = verify(result, 1000.0)
    error = bspline.tracking_error(spline, motion.times, motion.angles)
    report: dict[str, Any] = {
        "approach": config.approach,
        "config": config.path,
        "settings": {config.approach: settings, "limits": vars(config.limits),
                     "collision": "custom" if not isinstance(config.collision, str)
                     else config.collision},
        "guarantees": holds,
        config.approach: {**details, "knot_period": spline.knot_period},
        "tracking_error": {"rms": float(np.sqrt((error**2).mean())), "max": float(error.max()),
                           "per_joint_rms": dict(zip(robot.joint_names,
                                                     np.sqrt((error**2).mean(0)).tolist())),
                           **against_clip_only(result)},
        "motion_s": float(motion.times[-1] - motion.times[0]),
        "reference": {"mode": motion.mode, **motion.stats},
        "hand_error_m": hand_errors(result),
        "arm_direction_error_deg": arm_direction_errors(result),
        "timings": {"retarget_s": retarget_s, "approach_s": approach_s,
                    **{f"{config.approach}_{k}": v for k, v in timings.items()},
                    "total_s": time.perf_counter() - started},
        "limits_at_1kHz": check.summary(),
    }
    result.save(output / "trajectory.npz")
    atomic_write_json(output / "report.json", report)
    if config.plots:
        from splinemotion.plot import plot_result

        plot_result(result, output / "figures")
    animation = None
    if config.animation:
        from splinemotion.animate import animate, default_name

        animation = animate(result, output / default_name()).name
    failures = check.failures()
    if solved is not None and not solved.success:
        failures.insert(0, f"the {config.optimization.solver} solver did not solve the "
                           f"problem: {solved.status} (the "
                           "limits may be infeasible; see the worst limits below)")
    echo(f"[4/4] wrote {Path(config.output) / 'trajectory.npz'}, report.json"
         f"{', figures/' if config.plots else ''}"
         f"{f', {animation}' if animation else ''}")
    tracking = report["tracking_error"]
    echo(f"      tracking error {tracking['rms']:.4f} rad RMS, "
         + (f"{tracking['ratio']:.2f} x " if "ratio" in tracking else "")
         + f"the fit clipped to the angle limits {tracking['clip_only_rms']:.4f}"
         + (f", which collides in {100 * tracking['clip_only_in_collision']:.0f} % of the "
            "clip" if "clip_only_in_collision" in tracking else ""))
    hands, arms = report["hand_error_m"], report["arm_direction_error_deg"]
    if hands:
        rms = ", ".join(f"{100 * e['rms']:.1f}" for e in hands.values())
        echo(f"      against the performer: hands {rms} cm RMS"
             + (f", arm directions {max(e['rms'] for e in arms.values()):.1f} deg RMS at "
                "worst" if arms else ""))
    if failures:
        echo(f"limits NOT met ({len(failures)}), worst first:")
        for line in failures[:10]:
            echo(f"  {line}")
        return 1, report
    if check.complete:
        echo("every limit holds at 1 kHz")
    else:
        echo("angle, velocity and torque hold at 1 kHz; self-collision NOT checked ("
             + _collision_off(config) + ")")
    return 0, report


def _collision_off(config: RunConfig) -> str:
    """Which setting left the run without a collision model."""
    if config.collision == "none":
        return "collision: none"
    if config.approach == "optimization" and not config.optimization.collision:
        return "optimization.collision: false"
    if config.approach == "stream" and not config.stream.collision:
        return "stream.collision: false"
    if config.approach == "filter" and not config.filter.collision:
        return "filter.collision: false"
    return "the collision model holds no pairs"
