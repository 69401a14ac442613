"""The exception hierarchy and the CLI's exit codes, on a real infeasible problem."""

import json
import subprocess
import sys

import numpy as np
import pytest
import yaml

from conftest import clip_path, robot
from splinemotion.bvh import load_clip
from splinemotion.collision import default_model
from splinemotion.errors import (
    InfeasibleError,
    SolverError,
    SplinemotionError,
    UserError,
)
from splinemotion.limits import Rows
from splinemotion.qp import QpError, nearest_point
from splinemotion.retarget import retarget


def stuck_model():
    """Talos' capsule model plus a check point inside its left upper arm's capsule, on the
    same body: no posture clears that pair."""
    content = default_model("talos").to_dict()
    arm = next(c for c in content["capsules"] if c["name"] == "left_upper_arm")
    content["points"].append({"name": "stuck", "frame": arm["frame_a"],
                              "offset": [float(v) for v in arm["offset_a"]], "radius": 0.02})
    content["pairs"].append(["stuck", "left_upper_arm"])
    return json.loads(json.dumps(content, default=float))  # (plain numbers for YAML)


def test_each_kind_is_a_splinemotion_error_with_its_exit_code():
    assert issubclass(QpError, SolverError)
    for kind, code in ((UserError, 2), (InfeasibleError, 1), (SolverError, 1), (QpError, 1)):
        assert issubclass(kind, SplinemotionError)
        assert kind("x").exit_code == code


def test_an_infeasible_box_is_a_solver_error():
    """DAQP on rows that cannot all hold (x >= 1 and x <= -1 as hard box): a SolverError."""
    box = Rows(None, np.array([1.0]), np.array([-1.0]), ["x"])
    soft = [("wide", Rows(np.eye(1), np.array([-10.0]), np.array([10.0]), ["x"]), 1.0)]
    with pytest.raises(SolverError, match="DAQP"):
        nearest_point(np.zeros(1), box, soft)


def test_no_collision_free_first_posture_is_infeasible_in_python_and_exit_1(tmp_path):
    from splinemotion.collision import CollisionModel

    model = CollisionModel.from_dict(stuck_model())
    with pytest.raises(InfeasibleError, match="clears the capsule model at the first frame"):
        retarget(load_clip(str(clip_path("cmu_05_01")), 0.0, 0.2), robot("talos"),
                 collision=model)
    config = tmp_path / "run.yaml"
    config.write_text(yaml.safe_dump({
        "robot": "talos", "motion": {"bvh": str(clip_path("cmu_05_01")), "duration": 0.2},
        "collision": stuck_model(), "approach": "filter", "plots": False,
        "animation": False, "output": str(tmp_path / "out")}))
    out = subprocess.run([sys.executable, "-m", "splinemotion.cli", "run", str(config)],
                         capture_output=True, text=True)
    assert out.returncode == 1, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "clears the capsule model at the first frame" in lines[0]
    assert "Traceback" not in out.stderr and not (tmp_path / "out").exists()
