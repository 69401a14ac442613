"""Shared fixtures: the CMU clips bundled in ``data/mocap/`` and retargeted excerpts."""

import os
import signal
import subprocess
import sys
from functools import cache
from pathlib import Path

import pytest

from splinemotion.bvh import load_clip
from splinemotion.retarget import retarget
from splinemotion.robot import load_robot

REPOSITORY = Path(__file__).resolve().parents[1]
MOCAP = Path(os.environ.get("SPLINEMOTION_MOCAP", REPOSITORY / "data/mocap"))
CLIPS = sorted(p.stem for p in MOCAP.glob("*.bvh")) or [f"<no clips in {MOCAP}>"]
PROBLEM_ROWS: list[str] = []  # the CI constraint check's table (tests/test_problems.py)


def pytest_runtest_logreport(report):
    """Rows the problems' tests record (``record_property("constraint_row", ...)``), gathered
    where the summary is printed (the main process, also with pytest-xdist workers)."""
    if report.when == "call":
        PROBLEM_ROWS.extend(value for key, value in report.user_properties
                            if key == "constraint_row")


def pytest_terminal_summary(terminalreporter):
    if PROBLEM_ROWS:
        terminalreporter.section("constraint check: problems/ x approaches, verified at 1 kHz")
        for row in sorted(PROBLEM_ROWS):
            terminalreporter.write_line(row)


def clip_path(name: str) -> Path:
    """A clip of the repository's ``data/mocap/`` (or ``$SPLINEMOTION_MOCAP``): a missing clip
    fails the test (it never skips)."""
    path = MOCAP / f"{name}.bvh"
    if not path.exists():
        pytest.fail(f"mocap clip {path} not found (data/mocap/ is part of the repository)")
    return path


@cache
def robot(name: str):
    return load_robot(name)


@cache
def excerpt_motion(robot_name: str, duration: float = 2.0, mode: str = "raw",
                   clip: str | None = None):
    """The first ``duration`` seconds of ``clip`` (``data/mocap/`` name; None: the bundled
    clip), retargeted (by default the raw Theta(n), outside the robot's limits: what the
    approaches' limits are tested on)."""
    path = None if clip is None else str(clip_path(clip))
    return retarget(load_clip(path, 0.0, duration), robot(robot_name), mode=mode)


def splinemotion_process(*args, **kwargs) -> subprocess.Popen:
    """``python -m splinemotion.cli ARGS`` as a user's terminal starts it: Ctrl-C (SIGINT)
    at its default. A child inherits an ignored SIGINT, and something earlier in a test
    process can leave it ignored (measured: SIG_IGN in an xdist worker of the whole suite,
    where the Ctrl-C test's batch then ran to its end)."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        return subprocess.Popen([sys.executable, "-m", "splinemotion.cli", *map(str, args)],
                                text=True, **kwargs)
    finally:
        signal.signal(signal.SIGINT, previous)
