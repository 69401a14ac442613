"""A headless 3D view for reports and CI artefacts: the robot executing a result (blue) beside
the same robot posed with the retargeted human motion it tracks (red), as an animated GIF.

The robot is drawn as its kinematic skeleton (joint origins, parent to child, out to the hand
frames) from Pinocchio's forward kinematics; the GIF is written by matplotlib's Pillow writer
through a temporary file and a rename.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402
from matplotlib.animation import FuncAnimation, PillowWriter  # noqa: E402

from splinemotion import bspline  # noqa: E402
from splinemotion.output import atomic_file  # noqa: E402
from splinemotion.result import Result  # noqa: E402
from splinemotion.robot import Robot  # noqa: E402
from splinemotion.verify import robot_of  # noqa: E402


def skeleton(robot: Robot, q: np.ndarray) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """Points (P, 3) in the base frame -- the base, every joint origin, then each arm's hand
    frame -- and the (parent, child) segments between them."""
    model, data = robot.model, robot.data
    pin.framesForwardKinematics(model, data, q)
    points = [np.zeros(3)] + [data.oMi[i].translation.copy() for i in range(1, model.njoints)]
    segments = [(model.parents[i], i) for i in range(1, model.njoints)]
    for arm in robot.spec.arms:
        frame = model.frames[model.getFrameId(arm.hand)]
        points.append(data.oMf[model.getFrameId(arm.hand)].translation.copy())
        segments.append((frame.parentJoint, len(points) - 1))
    return np.array(points), segments


def animate(result: Result, path: str | Path, fps: float = 15.0, max_seconds: float | None = 20.0
            ) -> Path:
    """Write the GIF of ``result`` (at most ``max_seconds`` of motion) and return its path."""
    robot = robot_of(result)
    spline = result.spline
    end = spline.end_time if max_seconds is None else min(spline.end_time,
                                                          spline.start_time + max_seconds)
    times = np.arange(spline.start_time, end + 1e-9, 1.0 / fps)
    generated = spline.evaluate(times)
    reference = bspline.resample(result.reference_time, result.reference_angles, times)
    poses = [[skeleton(robot, q)[0] for q in curve] for curve in (reference, generated)]
    segments = skeleton(robot, generated[0])[1]
    everything = np.concatenate([np.concatenate(p) for p in poses])
    centre = 0.5 * (everything.min(axis=0) + everything.max(axis=0))
    reach = 0.5 * (everything.max(axis=0) - everything.min(axis=0)).max() + 0.05

    figure = plt.figure(figsize=(8, 4.4))
    lines = []
    for column, (title, color) in enumerate((("retargeted human motion", "red"),
                                             ("robot executing the result", "blue"))):
        ax = figure.add_subplot(1, 2, column + 1, projection="3d")
        ax.set_title(title, fontsize=10)
        for set_limits, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre):
            set_limits(c - reach, c + reach)
        ax.set_box_aspect((1, 1, 1))
        ax.view_init(elev=12, azim=35)
        ax.set_xticklabels([])
        ax.set_yticklabels([])
        ax.set_zticklabels([])
        lines.append([ax.plot([], [], [], color=color, lw=3, marker="o", ms=3)[0]
                      for _ in segments])
    caption = figure.suptitle("")

    def draw(n: int):
        for pose, column in zip(poses, lines):
            for (a, b), line in zip(segments, column):
                ends = pose[n][[a, b]]
                line.set_data(ends[:, 0], ends[:, 1])
                line.set_3d_properties(ends[:, 2])
        caption.set_text(f"{result.robot}  t = {times[n]:.2f} s")
        return [line for column in lines for line in column]

    movie = FuncAnimation(figure, draw, frames=len(times), blit=False)
    path = Path(path)
    try:
        with atomic_file(path) as tmp:
            movie.save(tmp, writer=PillowWriter(fps=fps), dpi=80)
    finally:
        plt.close(figure)
    return path
