"""The splinemotion command line, run as a user would (subprocess)."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from splinemotion.animate import default_name
from splinemotion.bvh import bundled_clip
from splinemotion.result import Result
from splinemotion.robot import load_robot


def run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "splinemotion.cli", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd)


def test_help():
    out = run("--help")
    assert out.returncode == 0
    for command in ("retarget", "decompose", "run", "stream", "plot", "verify"):
        assert command in out.stdout


def test_retarget_decompose_verify_pipeline(tmp_path):
    motion, trajectory = tmp_path / "motion.npz", tmp_path / "trajectory.npz"
    out = run("retarget", "--robot", "talos", "--duration", "1.5", "--mode", "raw",
              "-o", motion)
    assert out.returncode == 0, out.stderr
    assert "retargeted 181 frames" in out.stdout and "raw reference" in out.stdout
    out = run("decompose", motion, "--rate", "20", "-o", trajectory)
    assert out.returncode == 0, out.stderr
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["approach"] == "decomposition" and report["settings"]["rate"] == 20
    limits = report["limits_at_1kHz"]
    assert not limits["passed"] and limits["per_joint"]["arm_left_2_joint"]["angle_excess"] > 0
    result = Result.load(trajectory)
    assert result.spline.control_points.shape == (33, 18)
    assert np.isclose(result.spline.end_time, 1.5)
    # the raw motion exceeds Talos' limits: the verifier says where and exits 1
    out = run("verify", trajectory, "--rate", "1000")
    assert out.returncode == 1, out.stderr
    assert "FAIL" in out.stdout and "arm_left_2_joint: angle" in out.stdout
    assert "1501 samples at 1000 Hz" in out.stdout
    assert "reference: raw retargeting" in out.stdout


def test_feasible_retarget_is_the_default_and_verify_reports_the_performer(tmp_path):
    motion, trajectory = tmp_path / "motion.npz", tmp_path / "trajectory.npz"
    out = run("retarget", "--robot", "talos", "--duration", "1", "-o", motion)
    assert out.returncode == 0, out.stderr
    assert "feasible reference" in out.stdout
    saved = np.load(motion)
    assert str(saved["mode"]) == "feasible" and saved["arm_directions"].shape == (121, 6, 3)
    r = load_robot("talos")
    angles = saved["angles"]
    assert (angles >= r.position_lower).all() and (angles <= r.position_upper).all()
    assert run("decompose", motion, "-o", trajectory).returncode == 0
    out = run("verify", trajectory)
    assert "reference: feasible retargeting" in out.stdout
    # one line per hand and per arm segment, with the numbers the report has
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["approach"] == "decomposition"
    lines = [line for line in out.stdout.splitlines() if "arm direction" in line]
    assert len(lines) == 6 and all("deg RMS" in line for line in lines)
    assert sum("cm RMS" in line for line in out.stdout.splitlines()) == 2
    assert run("retarget", "--mode", "nonsense", "-o", motion).returncode == 2


def test_auto_rate_meets_threshold(tmp_path):
    motion = tmp_path / "motion.npz"
    assert run("retarget", "--robot", "g1", "--duration", "1", "-o", motion).returncode == 0
    out = run("decompose", motion, "--method", "least_squares", "--threshold", "0.1",
              "-o", tmp_path / "t.npz")
    assert out.returncode == 0, out.stderr
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["tracking_error"]["max"] <= 0.1
    # samples used as control points smooth the fast wrist motion: no rate reaches 0.01 rad
    out = run("decompose", motion, "--threshold", "0.01", "-o", tmp_path / "t.npz")
    assert out.returncode == 2
    assert "keeps the redundant decomposition within 0.01 rad for joint(s) " in out.stderr


def test_stream_writes_commands_and_a_verifiable_curve(tmp_path):
    commands, trajectory = tmp_path / "commands.csv", tmp_path / "trajectory.npz"
    out = run("stream", "--duration", "1.5", "--drive-rate", "200", "--commands", commands,
              "--result", trajectory)
    assert out.returncode == 0, out.stderr
    assert "segments final 50.0 ms after they end; 0 relaxed" in out.stderr
    lines = commands.read_text().splitlines()
    header = lines[0].split(",")
    assert header[:3] == ["time", "final_at", "q:torso_1_joint"] and len(header) == 2 + 3 * 18
    table = np.loadtxt(commands, delimiter=",", skiprows=1)
    np.testing.assert_allclose(np.diff(table[:, 0]), 1 / 200, atol=1e-8)
    result = Result.load(trajectory)
    assert table[0, 0] == result.spline.start_time
    # CMU's frame time is 0.0083333 s: the curve ends 6 us before 1.5 s, the grid at 1.495 s
    assert result.spline.end_time - 1 / 200 < table[-1, 0] <= result.spline.end_time
    np.testing.assert_allclose(table[:, 2:20], result.spline.evaluate(table[:, 0]), atol=1e-7)
    report = json.loads((tmp_path / "stream_report.json").read_text())
    assert report["settings"]["limiter"] == "joint" and report["relaxed_steps"] == 0
    check = run("verify", trajectory)  # no capsule model in it (--collision none), no meshes
    assert check.returncode == 3, check.stdout
    assert check.stdout.splitlines()[-1].startswith("NOT VERIFIED: angle, velocity, torque hold")


def test_horizon_stream_holds_frames_back_and_passes_the_mesh_check(tmp_path):
    trajectory = tmp_path / "trajectory.npz"
    out = run("stream", "--duration", "1", "--limiter", "horizon", "--latency", "0.1",
              "--collision", "default", "--commands", tmp_path / "c.csv", "--result",
              trajectory)
    assert out.returncode == 0, out.stderr
    assert "segments final 150.0 ms after they end; 0 relaxed, " in out.stderr
    report = json.loads((tmp_path / "stream_report.json").read_text())
    assert report["settings"]["latency"] == 0.1 and "fallback_steps" in report
    assert "before the point is kept" in report["guarantees"]["torque"]
    check = run("verify", trajectory, "--meshes")
    assert check.returncode == 0, check.stdout
    assert check.stdout.splitlines()[-1] == "PASS"


def test_stream_to_stdout(tmp_path):
    out = run("stream", "--duration", "0.5", "--limiter", "paper", "--result",
              tmp_path / "t.npz")
    assert out.returncode == 0, out.stderr
    rows = out.stdout.strip().splitlines()
    assert rows[0].startswith("time,final_at,") and len(rows) == 1 + 100  # 0 .. 0.495 s


def truncated_bvh(tmp_path):
    lines = bundled_clip().read_text().splitlines()
    path = tmp_path / "short.bvh"
    path.write_text("\n".join(lines[:-300]))
    return path


@pytest.mark.parametrize("make_args, message", [
    (lambda d: ("retarget", d / "missing.bvh", "-o", d / "m.npz"),
     "missing.bvh: cannot read BVH file"),
    (lambda d: ("retarget", truncated_bvh(d), "-o", d / "m.npz"),
     "short.bvh: truncated: header says 599 frames, file has 299"),
    (lambda d: ("retarget", "--robot", "atlas", "-o", d / "m.npz"),
     "unknown robot 'atlas'; allowed: g1, romeo, talos or a robot spec .yaml file"),
    (lambda d: ("retarget", "--joints", "arm_left_1_joint", "elbow", "-o", d / "m.npz"),
     "unknown joint 'elbow' for robot 'talos'; valid:"),
    (lambda d: ("verify", d / "nothing.npz"), "nothing.npz: no such file"),
    (lambda d: ("retarget", "--duration", "100", "--start", "10", "-o", d / "m.npz"),
     "excerpt start=10.0 s, duration=100.0 s is outside the clip"),
    (lambda d: ("stream", d / "missing.bvh", "--commands", d / "c.csv", "--result",
                d / "t.npz"), "missing.bvh: cannot read BVH file"),
    (lambda d: ("stream", "--duration", "0.04", "--commands", d / "c.csv", "--result",
                d / "t.npz"), "frames over at least one control-point period (0.050 s)"),
    (lambda d: ("stream", "--rate", "0", "--duration", "1", "--commands", d / "c.csv",
                "--result", d / "t.npz"), "argument --rate: must be a finite number in (0, 200]"),
])
def test_user_mistakes_are_one_line_no_traceback_no_output(tmp_path, make_args, message):
    out = run(*make_args(tmp_path))
    assert out.returncode == 2
    assert "Traceback" not in out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("splinemotion: error: ")
    assert message in lines[0]
    assert not any(Path(tmp_path).glob("*.npz")) and not any(Path(tmp_path).glob("*.csv"))


def test_nan_frame_is_reported_with_its_line(tmp_path):
    lines = bundled_clip().read_text().splitlines()
    motion_line = lines.index("MOTION")
    fields = lines[motion_line + 10].split()
    fields[5] = "nan"
    lines[motion_line + 10] = " ".join(fields)
    path = tmp_path / "nan.bvh"
    path.write_text("\n".join(lines))
    out = run("retarget", path, "-o", tmp_path / "m.npz")
    assert out.returncode == 2
    assert f"nan.bvh:{motion_line + 11}: frame 7 has nan in channel 5 (Hips)" in out.stderr


def test_readme_demo_writes_figures_and_animation_and_passes_the_mesh_check(tmp_path):
    """The README's demo command, with its output folder moved to a temporary one."""
    root = Path(__file__).resolve().parents[1]
    readme = (root / "README.md").read_text()
    demo = readme.split("## Set up on a fresh machine")[1].split("```bash\n")[1].split("\n")[0]
    steps = [step.strip() for step in demo.split("&&")]
    assert steps[-2:] == ["splinemotion run configs/talos_stream.yaml",
                          "splinemotion verify out/talos_stream/trajectory.npz --meshes"]
    config = (root / "configs/talos_stream.yaml").read_text()
    assert "output: ../out/talos_stream" in config
    moved = tmp_path / "talos_stream.yaml"
    moved.write_text(config.replace("output: ../out/talos_stream", f"output: {tmp_path / 'out'}"))
    out = run("run", moved)
    assert out.returncode == 0, out.stdout + out.stderr
    folder = tmp_path / "out"
    for name in ("trajectory.npz", "report.json", default_name(), "figures/angle.png",
                 "figures/velocity.png", "figures/torque.png", "figures/summary.png"):
        assert (folder / name).stat().st_size > 0, name
    check = run("verify", folder / "trajectory.npz", "--meshes")
    assert check.returncode == 0, check.stdout
    assert check.stdout.strip().endswith("PASS")
