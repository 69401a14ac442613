"""Exports of a trajectory for a controller: the curve sampled at a fixed rate, with torque.

Per sample (``1 / rate`` apart from the curve's start, and its end): the time (s, the
curve's own clock) and per joint the position (rad; m for a
prismatic joint), velocity (rad/s), acceleration (rad/s^2) of eq. (1) and the torque (N m; N)
of eq. (6), ``pinocchio.rnea`` with the result's armature at the locked posture it records.
Formats:

- ``csv``: a header ``time, q:<joint>..., v:<joint>..., a:<joint>..., tau:<joint>...`` and one
  line per sample (the ``stream`` command's column names);
- ``json``: ``{"joint_names", "units", "time", "position", "velocity", "acceleration",
  "effort"}``, the arrays as lists of per-sample rows;
- ``ros2``: a ``trajectory_msgs/msg/JointTrajectory`` as YAML (``header``, ``joint_names``,
  ``points`` with ``positions``, ``velocities``, ``accelerations``, ``effort`` and
  ``time_from_start: {sec, nanosec}`` from the first sample), loadable with any YAML reader.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import TextIO

import numpy as np

from splinemotion.bspline import Spline
from splinemotion.result import Result
from splinemotion.verify import robot_of, sample_count, torques

FORMATS = ("csv", "json", "ros2")
#: The file name ``export`` writes beside the trajectory when no output is given.
DEFAULT_NAMES = {"csv": "trajectory.csv", "json": "trajectory.json",
                 "ros2": "joint_trajectory.yaml"}
UNITS = {"time": "s", "position": "rad (m: prismatic)", "velocity": "rad/s (m/s)",
         "acceleration": "rad/s^2 (m/s^2)", "effort": "N m (N)"}


@dataclass(frozen=True)
class Samples:
    """The curve at ``time`` (N,); the other arrays (N, J) in the units of ``UNITS``."""

    joint_names: list[str]
    time: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    effort: np.ndarray


def export_times(spline: Spline, rate: float) -> np.ndarray:
    """Times ``1 / rate`` apart from the curve's start, and its end (the last interval may be
    shorter), so a controller's fixed period lands on every sample but the last."""
    sample_count(spline, rate)  # checks the rate and the size
    steps = np.arange(int(np.floor((spline.end_time - spline.start_time) * rate + 1e-9)) + 1)
    times = spline.start_time + steps / rate
    if spline.end_time - times[-1] > 1e-9:
        times = np.append(times, spline.end_time)
    return times


def sample(result: Result, rate: float) -> Samples:
    """``result``'s curve at ``export_times``."""
    times = export_times(result.spline, rate)
    q, v, a = (result.spline.evaluate(times, d) for d in range(3))
    return Samples(list(result.joint_names), times, q, v, a,
                   torques(robot_of(result).model, q, v, a))


def write(samples: Samples, form: str, handle: TextIO) -> None:
    """``samples`` in format ``form`` (one of ``FORMATS``) to a text ``handle``."""
    if form == "csv":
        header = ["time"] + [f"{kind}:{name}" for kind in ("q", "v", "a", "tau")
                             for name in samples.joint_names]
        handle.write(",".join(header) + "\n")
        table = np.column_stack([samples.time, samples.position, samples.velocity,
                                 samples.acceleration, samples.effort])
        np.savetxt(handle, table, fmt="%.17g", delimiter=",")
    elif form == "json":
        json.dump({"joint_names": samples.joint_names, "units": UNITS,
                   "time": samples.time.tolist(), "position": samples.position.tolist(),
                   "velocity": samples.velocity.tolist(),
                   "acceleration": samples.acceleration.tolist(),
                   "effort": samples.effort.tolist()}, handle, allow_nan=False)
        handle.write("\n")
    elif form == "ros2":
        _write_joint_trajectory(samples, handle)
    else:
        raise ValueError(f"format {form!r}; one of {', '.join(FORMATS)}")


def _write_joint_trajectory(samples: Samples, handle: TextIO) -> None:
    """YAML block style for the message, JSON flow lists (valid YAML) for the numbers: a
    PyYAML dump of 10^5 floats would take seconds."""
    elapsed = np.round((samples.time - samples.time[0]) * 1e9).astype(np.int64)
    handle.write("header:\n  stamp: {sec: 0, nanosec: 0}\n  frame_id: ''\n")
    handle.write(f"joint_names: {json.dumps(samples.joint_names)}\npoints:\n")
    for n, nanoseconds in enumerate(elapsed):
        handle.write(f"- positions: {json.dumps(samples.position[n].tolist())}\n"
                     f"  velocities: {json.dumps(samples.velocity[n].tolist())}\n"
                     f"  accelerations: {json.dumps(samples.acceleration[n].tolist())}\n"
                     f"  effort: {json.dumps(samples.effort[n].tolist())}\n"
                     f"  time_from_start: {{sec: {nanoseconds // 10**9}, "
                     f"nanosec: {nanoseconds % 10**9}}}\n")
