"""Every script in examples/ runs as a user would run it (a real process, small excerpts)."""

import subprocess
import sys
from pathlib import Path

import numpy as np

from conftest import clip_path
from splinemotion.bspline import decompose_redundant
from splinemotion.bvh import load_clip
from splinemotion.result import Result
from splinemotion.retarget import retarget
from splinemotion.robot import load_robot

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def example(name: str, *args, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(EXAMPLES / name), *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=600)


def test_every_example_is_tested_here():
    tested = {"retarget_filter_talos.py", "verify_result_talos.py", "stream_live_romeo.py",
              "optimize_hand_term_g1.py", "batch_library_talos.py"}
    assert {p.name for p in EXAMPLES.glob("*.py")} == tested


def test_retarget_filter_then_verify_the_file_it_wrote(tmp_path):
    out = example("retarget_filter_talos.py", "--seconds", 1.5, "-o", "t.npz", cwd=tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr
    assert out.stdout.strip().endswith("PASS")
    result = Result.load(tmp_path / "t.npz")
    assert result.robot == "talos" and result.reference_mode == "feasible"
    assert abs(result.spline.end_time - result.spline.start_time - 1.5) < 0.1
    check = example("verify_result_talos.py", "t.npz", cwd=tmp_path)
    assert check.returncode == 0 and check.stdout.strip().endswith("PASS"), check.stdout


def test_verify_example_fails_a_curve_beyond_the_limits(tmp_path):
    """The raw Theta(n), decomposed with no limit: beyond Talos' limits, exit 1."""
    robot = load_robot("talos")
    motion = retarget(load_clip(str(clip_path("cmu_05_01")), 0.0, 1.0), robot, mode="raw")
    spline = decompose_redundant(motion.times, motion.angles, 20.0)
    Result.of_motion(robot, spline, motion).save(tmp_path / "raw.npz")
    out = example("verify_result_talos.py", "raw.npz", cwd=tmp_path)
    assert out.returncode == 1, out.stdout
    verdict = out.stdout.split("\nFAIL")[1]  # the verdict, then each limit broken
    assert "arm_left_1_joint: angle" in verdict and "x limit at t=" in verdict


def test_stream_live_pushes_every_frame_and_holds_the_limits(tmp_path):
    out = example("stream_live_romeo.py", "--seconds", 1.0, cwd=tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr
    frames = int(out.stdout.split(" frames in")[0].split()[-1])
    assert frames == 121 and "limits hold at 1 kHz" in out.stdout  # 1 s of 120 Hz CMU


def test_optimize_with_the_hand_term(tmp_path):
    out = example("optimize_hand_term_g1.py", "--seconds", 1.0, "--weight", 20, "-o", "g.npz",
                  cwd=tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr
    assert out.stdout.strip().endswith("PASS")
    result = Result.load(tmp_path / "g.npz")
    assert result.robot == "g1" and np.all(np.isfinite(result.spline.control_points))


def test_batch_of_two_clips(tmp_path):
    out = example("batch_library_talos.py", clip_path("cmu_05_01"), clip_path("cmu_93_03"),
                  "-o", "b", "--seconds", 0.5, "--workers", 1, cwd=tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr
    rows = out.stdout.strip().splitlines()
    assert [r.split()[:3] for r in rows] == [["cmu_05_01", "talos", "passed"],
                                             ["cmu_93_03", "talos", "passed"]]
    assert (tmp_path / "b" / "runs" / "talos" / "cmu_93_03" / "trajectory.npz").exists()
