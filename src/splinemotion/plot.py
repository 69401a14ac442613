"""Figures like the paper's Figs. 3-14: per joint, angle, velocity and torque (and, where a
joint has an acceleration limit, acceleration) over time, the reference in red, the generated
curve in blue, the limits in black; plus a summary page.

The reference's velocity and torque come from its own least-squares B-spline fit at the
result's knot period (raw samples are too noisy to differentiate twice).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from splinemotion import bspline  # noqa: E402
from splinemotion import verify as check  # noqa: E402
from splinemotion.output import atomic_file  # noqa: E402
from splinemotion.result import Result  # noqa: E402

QUANTITIES = (("angle", "rad"), ("velocity", "rad/s"), ("torque", "N m"),
              ("acceleration", "rad/s^2"))


def _save(figure, path: Path) -> None:
    """Write through a temporary file and a rename (no partial figures)."""
    with atomic_file(path) as tmp:
        figure.savefig(tmp, dpi=110, format=path.suffix[1:])


def curves(result: Result, rate: float = 200.0):
    """Times (N,) and, per quantity of ``QUANTITIES``, the generated curve's and the
    reference's (N, J) values."""
    robot = check.robot_of(result)
    t = check.sample_times(result.spline, rate)
    generated = [result.spline.evaluate(t, d) for d in range(3)]
    reference_fit = bspline.fit_least_squares(result.reference_time, result.reference_angles,
                                              1.0 / result.spline.knot_period)
    reference = [reference_fit.evaluate(t, d) for d in range(3)]
    values = {}
    for name, (q, v, a) in (("generated", generated), ("reference", reference)):
        values[name] = {"angle": q, "velocity": v, "acceleration": a,
                        "torque": check.torques(robot.model, q, v, a)}
    return t, values["generated"], values["reference"]


def plot_result(result: Result, folder: str | Path, formats: tuple[str, ...] = ("png",)
                ) -> list[Path]:
    """Write every figure of ``make_figures`` in each format; returns the files."""
    written = []
    for name, figure in make_figures(result).items():
        for fmt in formats:
            written.append(Path(folder) / f"{name}.{fmt}")
            _save(figure, written[-1])
        plt.close(figure)
    return written


def make_figures(result: Result) -> dict:
    """One figure per quantity (one axis per joint, in joint order; acceleration only where
    a joint has a limit, its lines on those joints) and a summary page."""
    t, generated, reference = curves(result)
    accelerations = result.acceleration_limits
    limits = {"angle": (result.position_lower, result.position_upper),
              "velocity": (-result.velocity_limit, result.velocity_limit),
              "torque": (-result.torque_limit, result.torque_limit),
              "acceleration": (-accelerations, accelerations)}
    names = result.joint_names
    columns = 3
    rows = int(np.ceil(len(names) / columns))
    out = {}
    for quantity, unit in QUANTITIES:
        if quantity == "acceleration" and not np.isfinite(accelerations).any():
            continue
        gen, ref = generated[quantity], reference[quantity]
        figure, axes = plt.subplots(rows, columns, figsize=(4.2 * columns, 2.3 * rows),
                                    sharex=True, squeeze=False)
        low, high = limits[quantity]
        for j, name in enumerate(names):
            ax = axes.flat[j]
            ax.plot(t, ref[:, j], color="red", lw=0.8, label="original")
            ax.plot(t, gen[:, j], color="blue", lw=1.0, label="generated")
            if np.isfinite(high[j]):
                ax.axhline(low[j], color="black", lw=0.8, label=f"limit {low[j]:.3g}")
                ax.axhline(high[j], color="black", lw=0.8, ls="--",
                           label=f"limit {high[j]:.3g}")
            ax.set_title(name, fontsize=9)
            ax.set_ylabel(f"{quantity} [{unit}]", fontsize=8)
            ax.tick_params(labelsize=7)
            ax.legend(fontsize=6, loc="upper right")
        for ax in axes.flat[len(names):]:
            ax.remove()
        for ax in axes[-1]:
            ax.set_xlabel("time [s]", fontsize=8)
        figure.suptitle(f"{result.robot}: {quantity} (red original, blue generated, black "
                        "limits)")
        figure.tight_layout()
        out[quantity] = figure
    out["summary"] = _summary(result)
    return out


def _summary(result: Result):
    verification = check.verify(result, 1000.0)
    error = bspline.tracking_error(result.spline, result.reference_time,
                                   result.reference_angles)
    names = [j.name for j in verification.joints]
    figure, axes = plt.subplots(1, 2, figsize=(13, 0.32 * len(names) + 1.5))
    y = np.arange(len(names))
    bars = [("velocity", [j.velocity_ratio for j in verification.joints]),
            ("torque", [j.torque_ratio for j in verification.joints])]
    if verification.acceleration_checked:
        bars.append(("acceleration", [j.acceleration_ratio or 0.0
                                      for j in verification.joints]))
    height = 0.8 / len(bars)
    for offset, (label, values) in enumerate(bars):
        axes[0].barh(y + height * offset, values, height=height, label=label)
    axes[0].axvline(1.0, color="black", lw=1.0, label="limit")
    axes[0].set_yticks(y + 0.4 - height / 2, names, fontsize=7)
    axes[0].set_xlabel("worst |value| / limit at 1 kHz")
    axes[0].legend(fontsize=8)
    axes[1].barh(y, np.sqrt((error**2).mean(axis=0)), color="gray")
    axes[1].set_yticks(y, names, fontsize=7)
    axes[1].set_xlabel("RMS angle error to the reference [rad]")
    hands = "; ".join(f"{name} {e['rms'] * 100:.1f} cm RMS" for name, e in
                      check.hand_errors(result).items())
    arms = check.arm_direction_errors(result)
    worst_arm = max(arms, key=lambda k: arms[k]["rms"]) if arms else None
    verdict = ("limits NOT met" if not verification.passed else "every limit holds"
               if verification.complete else "angle, velocity, torque hold; collision not "
               "checked")
    excess = max(j.angle_excess for j in verification.joints)
    figure.suptitle(f"{result.robot}: {verdict} (worst angle excess {excess:.2g} rad), "
                    f"{result.reference_mode} reference"
                    + (f"\nagainst the performer: hands {hands}" if hands else "")
                    + (f"; arm directions {arms[worst_arm]['rms']:.1f} deg RMS at worst "
                       f"({worst_arm})" if worst_arm else ""))
    figure.tight_layout()
    return figure
