"""The problem instances in problems/: each is solved and re-checked at 1 kHz."""

from pathlib import Path

import pytest

from conftest import clip_path
from splinemotion.config import load_config
from splinemotion.runs import run

PROBLEMS = sorted((Path(__file__).resolve().parents[1] / "problems").glob("*.yaml"))


@pytest.mark.parametrize("path", PROBLEMS, ids=[p.stem for p in PROBLEMS])
def test_problem_is_solved_within_the_limits(path, tmp_path, capsys):
    config = load_config(path)
    clip_path(Path(config.motion.bvh).stem)  # skips when the shared clips are absent
    config.output = str(tmp_path)
    code, report = run(config, echo=lambda line: None)
    limits = report["limits_at_1kHz"]
    with capsys.disabled():
        print(f"\n{path.stem:<14} {report['approach']:<13} exit {code}  velocity "
              f"{limits['worst_velocity_ratio']:.4f} x  torque {limits['worst_torque_ratio']:.4f}"
              f" x  angle excess {limits['worst_angle_excess']:.1e} rad  tracking RMS "
              f"{report['tracking_error']['rms']:.4f} rad  {report['timings']['total_s']:.1f} s")
    assert code == 0, limits["failures"]
