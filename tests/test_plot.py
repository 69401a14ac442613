"""Figures: files exist, one axis per joint, limit lines drawn at the enforced values."""

import subprocess
import sys

import numpy as np

from conftest import excerpt_motion, robot
from splinemotion import bspline
from splinemotion.plot import make_figures
from splinemotion.result import Result


def result():
    r, motion = robot("g1"), excerpt_motion("g1", 1.0)
    spline = bspline.decompose_redundant(motion.times, motion.angles, 20)
    out = Result.from_robot(r, spline, motion.times, motion.angles)
    out.velocity_limit = out.velocity_limit * 0.5  # an enforced value unlike the URDF's
    return out


def test_one_axis_per_joint_and_limit_lines_at_the_enforced_values():
    res = result()
    figures = make_figures(res)
    assert set(figures) == {"angle", "velocity", "torque", "summary"}
    limits = {"angle": (res.position_lower, res.position_upper),
              "velocity": (-res.velocity_limit, res.velocity_limit),
              "torque": (-res.torque_limit, res.torque_limit)}
    for quantity, (low, high) in limits.items():
        axes = figures[quantity].axes
        assert [ax.get_title() for ax in axes] == res.joint_names
        for j, ax in enumerate(axes):
            lines = {line.get_label(): line for line in ax.get_lines()}
            assert {"original", "generated"} <= set(lines)
            assert lines["original"].get_color() == "red"
            assert lines["generated"].get_color() == "blue"
            drawn = sorted(np.unique(line.get_ydata())[0] for label, line in lines.items()
                           if label.startswith("limit"))
            assert np.allclose(drawn, [low[j], high[j]])


def test_cli_writes_the_files(tmp_path):
    res = result()
    res.save(tmp_path / "trajectory.npz")
    out = subprocess.run([sys.executable, "-m", "splinemotion.cli", "plot",
                          str(tmp_path / "trajectory.npz"), "--format", "png", "pdf"],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    for name in ("angle", "velocity", "torque", "summary"):
        for fmt in ("png", "pdf"):
            path = tmp_path / "figures" / f"{name}.{fmt}"
            assert path.exists() and path.stat().st_size > 1000
    assert not list((tmp_path / "figures").glob(".*"))  # no temporary files left


def test_summary_page_states_the_hand_errors():
    from splinemotion.verify import hand_errors

    r, motion = robot("g1"), excerpt_motion("g1", 1.0)
    spline = bspline.decompose_redundant(motion.times, motion.angles, 20)
    res = Result.from_robot(r, spline, motion.times, motion.angles, motion.hand_frames,
                            motion.hand_positions)
    title = make_figures(res)["summary"]._suptitle.get_text()
    errors = hand_errors(res)
    assert set(errors) == set(motion.hand_frames)
    for name, error in errors.items():
        assert f"{name} {error['rms'] * 100:.1f} cm RMS" in title


def test_an_acceleration_limit_gets_its_figure_and_bars():
    res = result()
    assert "acceleration" not in make_figures(res)
    res.acceleration_limit = np.full(len(res.joint_names), np.inf)
    res.acceleration_limit[2] = 7.5
    figures = make_figures(res)
    axes = figures["acceleration"].axes
    for j, ax in enumerate(axes):
        drawn = sorted(np.unique(line.get_ydata())[0] for line in ax.get_lines()
                       if line.get_label().startswith("limit"))
        assert drawn == ([-7.5, 7.5] if j == 2 else [])
    generated = next(line for line in axes[2].get_lines() if line.get_label() == "generated")
    t, y = generated.get_data()
    np.testing.assert_allclose(y, res.spline.evaluate(t, 2)[:, 2], atol=1e-9)
    legend = figures["summary"].axes[0].get_legend_handles_labels()[1]
    assert {"velocity", "torque", "acceleration"} <= set(legend)
