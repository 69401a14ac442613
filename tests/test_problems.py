"""The CI constraint check: every instance in problems/ solved with each approach and
re-checked at 1 kHz by the verifier; the table is printed at the end of the test run.

Every approach must meet every limit (angle, velocity, torque; the filter's default sweep and
the real-time joint limiter also the capsule model where the instance has one): the run
exits 0 only when the verifier passes.
"""

from pathlib import Path

import pytest

from conftest import clip_path
from splinemotion.config import load_config
from splinemotion.runs import run

PROBLEMS = sorted((Path(__file__).resolve().parents[1] / "problems").glob("*.yaml"))
APPROACHES = ("filter", "optimization", "stream")


@pytest.mark.parametrize("approach", APPROACHES)
@pytest.mark.parametrize("path", PROBLEMS, ids=[p.stem for p in PROBLEMS])
def test_problem_is_solved_within_the_limits(path, approach, tmp_path, record_property):
    config = load_config(path)
    clip_path(Path(config.motion.bvh).stem)  # fails when the bundled clip is missing
    config.output, config.approach, config.animation = str(tmp_path), approach, False
    code, report = run(config, echo=lambda line: None)
    limits = report["limits_at_1kHz"]
    capsules = limits.get("min_capsule_clearance")
    record_property("constraint_row", (
        f"{path.stem:<13} {approach:<13} exit {code}  angle excess "
        f"{limits['worst_angle_excess']:8.1e} rad  velocity {limits['worst_velocity_ratio']:.4f} x"
        f"  torque {limits['worst_torque_ratio']:.4f} x  capsules "
        f"{'  -   ' if capsules is None else f'{capsules:+.3f}'} m  tracking RMS "
        f"{report['tracking_error']['rms']:.4f} rad  {report['timings']['total_s']:6.1f} s"))
    assert code == 0, limits["failures"]
