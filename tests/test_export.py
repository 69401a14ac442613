"""Exports: the CSV, JSON and ROS 2 JointTrajectory files read back match the curve (scipy's
B-spline) and the torque (pinocchio.rnea with the armature) at their samples."""

import csv
import json

import numpy as np
import pinocchio as pin
import pytest
import yaml
from scipy.interpolate import BSpline

from splinemotion import cli
from splinemotion.result import Result
from splinemotion.verify import robot_of

CONFIG = ("robot: romeo\nmotion: {bvh: bundled, start: 0.5, duration: 1.2}\n"
          "retarget: {mode: raw}\ncollision: none\napproach: filter\nplots: false\n"
          "animation: false\noutput: run\n")


@pytest.fixture(scope="module")
def trajectory(tmp_path_factory):
    folder = tmp_path_factory.mktemp("export")
    (folder / "run.yaml").write_text(CONFIG)
    assert cli.main(["run", str(folder / "run.yaml")]) in (0, 1)
    return folder / "run" / "trajectory.npz"


def oracle(result: Result, times: np.ndarray):
    """Position, velocity, acceleration by scipy; torque by pinocchio.rnea (armature in the
    model), each (N, J)."""
    spline = result.spline
    knots = spline.start_time + spline.knot_period * np.arange(
        -3, spline.control_points.shape[0] + 1)
    curve = BSpline(knots, spline.control_points, 3)
    q, v, a = curve(times), curve.derivative(1)(times), curve.derivative(2)(times)
    model = robot_of(result).model
    assert np.all(model.armature == result.armature)
    data = model.createData()
    tau = np.array([pin.rnea(model, data, *x) for x in zip(q, v, a)])
    return q, v, a, tau


def test_csv_matches_the_curve_and_rnea(trajectory, tmp_path):
    out = tmp_path / "t.csv"
    assert cli.main(["export", str(trajectory), "--rate", "250", "-o", str(out)]) == 0
    result = Result.load(trajectory)
    with open(out) as handle:
        header = next(csv.reader(handle))
    names = result.joint_names
    assert header == ["time"] + [f"{k}:{n}" for k in ("q", "v", "a", "tau") for n in names]
    table = np.loadtxt(out, delimiter=",", skiprows=1)
    times = table[:, 0]
    np.testing.assert_allclose(np.diff(times)[:-1], 1 / 250, rtol=0, atol=1e-12)
    assert 0 < times[-1] - times[-2] <= 1 / 250 + 1e-12
    assert times[0] == result.spline.start_time and times[-1] == result.spline.end_time
    J = len(names)
    for column, expected in enumerate(oracle(result, times)):
        np.testing.assert_allclose(table[:, 1 + column * J:1 + (column + 1) * J], expected,
                                   rtol=0, atol=1e-9)
    assert np.abs(table[:, 1 + 3 * J:]).max() > 1.0  # real torques (gravity on the arms)


def test_ros2_joint_trajectory_reads_back(trajectory, tmp_path):
    """A plain YAML reader gets a JointTrajectory message: names, points with every field,
    time_from_start as sec + nanosec from the first sample."""
    out = tmp_path / "jt.yaml"
    assert cli.main(["export", str(trajectory), "--format", "ros2", "--rate", "100",
                     "-o", str(out)]) == 0
    message = yaml.safe_load(out.read_text())
    result = Result.load(trajectory)
    assert message["joint_names"] == result.joint_names
    assert message["header"] == {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": ""}
    points = message["points"]
    elapsed = np.array([p["time_from_start"]["sec"] + 1e-9 * p["time_from_start"]["nanosec"]
                        for p in points])
    assert all(0 <= p["time_from_start"]["nanosec"] < 10**9 for p in points)
    times = result.spline.start_time + elapsed
    np.testing.assert_allclose(np.diff(elapsed)[:-1], 0.01, rtol=0, atol=1e-9)
    for key, expected in zip(("positions", "velocities", "accelerations", "effort"),
                             oracle(result, times)):
        np.testing.assert_allclose(np.array([p[key] for p in points]), expected, rtol=0,
                                   atol=1e-7)  # times carried in whole nanoseconds


def test_json_export_and_stdout(trajectory, tmp_path, capsys):
    out = tmp_path / "t.json"
    assert cli.main(["export", str(trajectory), "--format", "json", "--rate", "50",
                     "-o", str(out)]) == 0
    content = json.loads(out.read_text())
    result = Result.load(trajectory)
    expected = oracle(result, np.array(content["time"]))
    for key, values in zip(("position", "velocity", "acceleration", "effort"), expected):
        np.testing.assert_allclose(np.array(content[key]), values, rtol=0, atol=1e-9)
    assert content["units"]["effort"].startswith("N m")
    capsys.readouterr()
    assert cli.main(["export", str(trajectory), "--rate", "50", "-o", "-"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == len(content["time"]) + 1 and lines[0].startswith("time,q:")


def test_default_name_and_bad_input(trajectory, tmp_path, capsys):
    assert cli.main(["export", str(trajectory), "--format", "ros2", "--rate", "20"]) == 0
    assert (trajectory.parent / "joint_trajectory.yaml").is_file()
    with pytest.raises(SystemExit) as exit_:
        cli.main(["export", str(trajectory), "--rate", "0"])
    assert exit_.value.code == 2 and "argument --rate" in capsys.readouterr().err
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    assert cli.main(["export", str(bad), "-o", str(tmp_path / "x.csv")]) == 2
    assert "bad.npz" in capsys.readouterr().err and not (tmp_path / "x.csv").exists()
