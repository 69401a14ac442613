"""Run configurations: schema errors name the key; the shipped configs run."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from splinemotion.animate import default_name
from splinemotion.config import load_config
from splinemotion.errors import UserError
from splinemotion.filtering import PREVIEW_TRUST
from splinemotion.result import Result

ROOT = Path(__file__).resolve().parents[1]


def cli(*args):
    return subprocess.run([sys.executable, "-m", "splinemotion.cli", *map(str, args)],
                          capture_output=True, text=True)


def write(tmp_path, text):
    path = tmp_path / "run.yaml"
    path.write_text(text)
    return path


GOOD = "robot: g1\nmotion: {bvh: bundled, duration: 1.0}\ncollision: none\noutput: out\n"


def test_paths_are_relative_to_the_config(tmp_path):
    config = load_config(write(tmp_path, GOOD + "filter: {rate: 10, fixed_end: true}\n"))
    assert config.output == str(tmp_path / "out")
    assert config.filter.rate == 10.0 and config.filter.fixed_end is True
    assert config.motion.bvh == "bundled" and config.collision == "none"


@pytest.mark.parametrize("text, message", [
    ("robot: g1\nmotion: {bvh: bundled}\n", "missing key 'output'"),
    ("robot: atlas\nmotion: {bvh: bundled}\noutput: o\n",
     "robot: unknown robot 'atlas'; allowed: g1, romeo, talos or a robot spec"),
    (GOOD + "filter: {fractoin: 0.5}\n", r"filter: unknown key 'fractoin'; allowed: mode"),
    (GOOD + "filter: {passes: many}\n", r"filter.passes: expected int, got 'many'"),
    (GOOD + "filter: {velocity_check: exact}\n", "filter.velocity_check must be one of peak, mid"),
    (GOOD + "approach: magic\n", "approach 'magic' unknown; allowed: filter"),
    (GOOD + "stream: {limiter: psychic}\n",
     "run.yaml: stream.limiter must be one of paper, eq19, joint, horizon, got 'psychic'"),
    (GOOD + "stream: {torque_point: 3}\n", "stream: unknown key 'torque_point'"),
    (GOOD + "optimization: {hessian: newton}\n",
     "run.yaml: optimization.hessian must be one of auto, objective, exact, lbfgs"),
    (GOOD + "optimization: {torque_margin: 1.5}\n",
     r"optimization.torque_margin must be a finite number in \[0, 0.99\]"),
    (GOOD + "optimization: {contact_lookahead: -0.01}\n",
     "optimization.contact_lookahead must be a finite number in \\[0, 0.5\\] m"),
    (GOOD + "limits: {torque_scale: half}\n", "limits.torque_scale: expected float"),
    ("robot: g1\nmotion: {bvh: a.bvh, file: m.npz}\noutput: o\n", "exactly one of 'bvh'"),
    (GOOD + "colour: red\n", "unknown key 'colour'; allowed: robot, motion"),
    ("robot: [g1\n", r"run.yaml:2: not valid YAML \(expected .,. or .\]."),
    ("robot: g1\nmotion: {bvh: bundled, skeleton_map: maps/studio.yaml}\noutput: o\n",
     r"run.yaml: motion.skeleton_map: .*maps/studio.yaml: cannot read skeleton map"),
    ("robot: g1\nmotion: {file: m.npz, skeleton_map: cmu}\noutput: o\n",
     "motion.skeleton_map reads a BVH clip; motion.file was retargeted already"),
])
def test_schema_errors_name_the_key(tmp_path, text, message):
    with pytest.raises(UserError, match=message):
        load_config(write(tmp_path, text))


def test_skeleton_map_by_name_or_file(tmp_path):
    """A built-in name stays a name; a file is relative to the config and checked on load."""
    assert load_config(write(tmp_path, GOOD.replace("duration: 1.0", "duration: 1.0, "
                                                    "skeleton_map: mixamo"))
                       ).motion.skeleton_map == "mixamo"
    (tmp_path / "maps").mkdir()
    (tmp_path / "maps/studio.yaml").write_text("joints: {hips: Hips}\n")
    with pytest.raises(UserError, match=r"motion.skeleton_map: .*studio.yaml: "
                                        r"joints.left_hip is missing"):
        load_config(write(tmp_path, GOOD.replace("duration: 1.0", "duration: 1.0, "
                                                 "skeleton_map: maps/studio.yaml")))


def test_shipped_configs_load():
    for path in sorted((ROOT / "configs").glob("*.yaml")):
        assert load_config(path).approach in ("filter", "optimization", "stream")


def test_run_writes_result_and_report(tmp_path):
    config = write(tmp_path, GOOD)
    out = cli("run", config)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "every limit holds" not in out.stdout  # (collision: none: not all four checked)
    assert "self-collision NOT checked (collision: none)" in out.stdout
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    limits = report["limits_at_1kHz"]
    assert report["approach"] == "filter" and limits["passed"] and not limits["complete"]
    preview = report["filter"]["preview"]  # the sweep's default: what it did, in the report
    assert preview["followed"] is (preview["excess"] <= PREVIEW_TRUST)
    assert preview["iterations"] > 0 and preview["seconds"] > 0 and "; preview " in out.stdout
    assert limits["checked"] == ["angle", "velocity", "torque"]
    assert list(limits["not_checked"]) == ["collision"]
    assert (tmp_path / "out" / "figures" / "summary.png").exists()
    assert (tmp_path / "out" / default_name()).exists()
    result = Result.load(tmp_path / "out" / "trajectory.npz")
    assert set(report["hand_error_m"]) == set(result.hand_frames) and result.hand_frames
    assert all(0 < e["rms"] <= e["max"] < 0.5 for e in report["hand_error_m"].values())
    check = cli("verify", tmp_path / "out" / "trajectory.npz")
    assert check.returncode == 3, check.stdout  # no capsule model in it, no --meshes
    assert check.stdout.splitlines()[-1].startswith("NOT VERIFIED: angle, velocity, torque "
                                                    "hold; collision not checked")


def test_run_says_when_limits_are_not_met(tmp_path):
    """30 % of the torque on Talos holding the dancer's raw arm angles: the paper's filter
    cannot meet it everywhere and says which limit, where, with exit code 1 (on the feasible
    reference, which the robot can hold, it meets them)."""
    config = write(tmp_path, "robot: talos\nmotion: {bvh: bundled, duration: 1.5}\n"
                             "retarget: {mode: raw}\n"
                             "limits: {torque_scale: 0.3}\ncollision: none\noutput: out\n"
                             "filter: {mode: paper}\nplots: false\n")
    out = cli("run", config)
    assert out.returncode == 1, out.stdout + out.stderr
    assert "limits NOT met" in out.stdout and "torque" in out.stdout
    assert (tmp_path / "out" / "trajectory.npz").exists()


def test_stream_run_holds_every_limit(tmp_path):
    config = write(tmp_path, "robot: talos\nmotion: {bvh: bundled, duration: 1.5}\n"
                             "approach: stream\nstream: {limiter: joint}\noutput: out\n"
                             "plots: false\n")
    out = cli("run", config)
    assert out.returncode == 0, out.stdout + out.stderr
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["approach"] == "stream" and report["limits_at_1kHz"]["passed"]
    assert report["stream"]["relaxed_steps"] == 0
    assert report["guarantees"]["velocity"].startswith("for all t")
