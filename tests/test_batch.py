"""Batches on Dask with real processes: rows equal single runs, a worker killed mid-batch, a
corrupt clip and a task past its timeout, resuming, Ctrl-C."""

from __future__ import annotations

import os
import signal
import subprocess
import threading
import time
from pathlib import Path

import pytest

from conftest import clip_path, splinemotion_process
from splinemotion.batch import BatchSettings, Clip, batch, discover
from splinemotion.config import load_config
from splinemotion.errors import UserError
from splinemotion.runs import run

CONFIG = ("robot: talos\nmotion: {bvh: bundled}\nretarget: {mode: raw}\napproach: filter\n"
          "plots: false\nanimation: false\noutput: unused\n")


def library(folder: Path, lines: list[str]) -> tuple[Path, Path]:
    (folder / "run.yaml").write_text(CONFIG)
    (folder / "clips.txt").write_text("\n".join(lines) + "\n")
    return folder / "run.yaml", folder / "clips.txt"


def test_clips_from_files_folders_globs_and_manifests(tmp_path):
    clip = clip_path("cmu_05_01")
    (tmp_path / "lib" / "deeper").mkdir(parents=True)
    for name in ("a.bvh", "deeper/b.bvh"):
        (tmp_path / "lib" / name).write_bytes(clip.read_bytes())
    (tmp_path / "m.txt").write_text(f"# a comment\n{clip} 1.0 2.0 g1\n\n{clip.parent}/"
                                    "cmu_93_03.bvh 0 - romeo  # the rest of the clip\n")
    assert [c.name for c in discover([str(tmp_path / "lib")])] == ["a", "b"]
    assert [c.name for c in discover([str(tmp_path / "lib" / "**" / "*.bvh")])] == ["a", "b"]
    assert discover([str(tmp_path / "m.txt")]) == [
        Clip(str(clip), 1.0, 2.0, "g1"), Clip(str(clip.parent / "cmu_93_03.bvh"), 0.0, None,
                                              "romeo")]
    for lines, message in ((["nothing.bvh"], "m.txt:1: nothing.bvh: no such file"),
                           ([f"{clip} x"], "m.txt:1: start and duration must be numbers"),
                           ([f"{clip} 0 1 atlas"], "m.txt:1: unknown robot 'atlas'; allowed: g1"),
                           ([f"{clip} 0 -1"], "m.txt:1: start must be in"),
                           ([f"{clip}", f"{tmp_path / 'lib' / 'a.bvh'}", "", f"{clip}"],
                            "two clips named 'cmu_05_01'")):
        (tmp_path / "m.txt").write_text("\n".join(lines) + "\n")
        with pytest.raises(UserError, match=message):
            discover([str(tmp_path / "m.txt")])
    with pytest.raises(UserError, match="matches no file"):
        discover([str(tmp_path / "none" / "*.bvh")])


def test_each_row_equals_the_single_clip_run(tmp_path):
    """Acceptance (reduced: two clips x two robots): status, RMS to 1e-9 and the ratios of
    every row equal those of `splinemotion run` on the same clip and robot."""
    config, clips = library(tmp_path, [f"{clip_path('cmu_05_01')} 0 1.5",
                                       f"{clip_path('cmu_93_03')} 0.5 1.5"])
    code, rows = batch(config, [str(clips)], tmp_path / "out",
                       BatchSettings(robots=("talos", "g1"), workers=2))
    assert code == 0 and [r["status"] for r in rows] == ["passed"] * 4
    for row in rows:
        single = load_config(config)
        single.robot, single.output = row["robot"], str(tmp_path / "single")
        single.motion.bvh = str(clip_path(row["clip"]))
        single.motion.start, single.motion.duration = (0.0 if row["clip"] == "cmu_05_01"
                                                       else 0.5), 1.5
        exit_code, report = run(single, echo=lambda line: None)
        limits = report["limits_at_1kHz"]
        assert (row["exit"], row["status"]) == (exit_code, "passed")
        assert row["rms"] == pytest.approx(report["tracking_error"]["rms"], abs=1e-9)
        for key in ("worst_velocity_ratio", "worst_torque_ratio", "min_capsule_clearance"):
            assert row[key] == pytest.approx(limits.get(key), abs=1e-9), key
    summary = (tmp_path / "out" / "summary.csv").read_text().splitlines()
    assert len(summary) == 5 and summary[0].startswith("clip,robot,status,exit")
    assert (tmp_path / "out" / "summary.png").stat().st_size > 0
    assert sorted(p.name for p in (tmp_path / "out" / "g1" / "cmu_93_03").iterdir()) == [
        "report.json", "trajectory.npz"]


def long_clip(folder: Path, repeats: int = 20) -> Path:
    """CMU 05_02 with its frames played ``repeats`` times (187 s): a task far slower than
    the others (over a minute alone)."""
    text = clip_path("cmu_05_02").read_text()
    head, _, frames = text.partition("MOTION\n")
    lines = frames.splitlines()
    rows = lines[2:] * repeats
    path = folder / "long.bvh"
    path.write_text(f"{head}MOTION\nFrames: {len(rows)}\n{lines[1]}\n" + "\n".join(rows) + "\n")
    return path


def test_a_corrupt_clip_and_a_timeout_are_rows_and_a_rerun_redoes_only_them(tmp_path):
    good = [f"{clip_path(name)} 0 1" for name in ("cmu_05_01", "cmu_05_03", "cmu_93_03")]
    text = clip_path("cmu_05_10").read_text()
    (tmp_path / "corrupt.bvh").write_text(text[: len(text) // 2])  # cut in its frames
    config, clips = library(tmp_path, good + [f"{tmp_path / 'corrupt.bvh'} 0 1",
                                              f"{long_clip(tmp_path)}"])
    # the others take a few seconds each alone, 2-3x that on a loaded CI machine
    settings = BatchSettings(workers=2, timeout=30.0)
    code, rows = batch(config, [str(clips)], tmp_path / "out", settings)
    status = {r["clip"]: r["status"] for r in rows}
    assert code == 1
    assert status == {"cmu_05_01": "passed", "cmu_05_03": "passed", "cmu_93_03": "passed",
                      "corrupt": "error", "long": "timeout"}, rows
    corrupt = next(r for r in rows if r["clip"] == "corrupt")
    assert "corrupt.bvh" in corrupt["message"] and "truncated" in corrupt["message"]
    assert sorted(p.name for p in (tmp_path / "out" / "talos").iterdir()) == [
        "cmu_05_01", "cmu_05_03", "cmu_93_03"]  # no marker, lock or staged folder left
    done = {name: (tmp_path / "out" / "talos" / name / "report.json").stat().st_mtime_ns
            for name in ("cmu_05_01", "cmu_05_03", "cmu_93_03")}
    (tmp_path / "corrupt.bvh").write_text(clip_path("cmu_05_10").read_text())  # repaired
    code, rows = batch(config, [str(clips)], tmp_path / "out", settings)
    assert {r["clip"]: r["status"] for r in rows}["corrupt"] == "passed"
    assert {name: (tmp_path / "out" / "talos" / name / "report.json").stat().st_mtime_ns
            for name in done} == done  # the passed ones were not redone


def test_a_worker_killed_mid_batch_and_every_clip_still_done(tmp_path):
    """A Dask cluster started for the test (two worker processes); once the first task is
    done one worker is killed (SIGKILL): its nanny restarts it, Dask re-runs its task."""
    from distributed import Client, LocalCluster

    names = ("cmu_05_01", "cmu_05_03", "cmu_05_05", "cmu_05_10", "cmu_93_03", "cmu_05_02")
    config, clips = library(tmp_path, [f"{clip_path(name)} 0 1.5" for name in names])
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        pids = list(client.run(os.getpid).values())
        killed = threading.Event()

        def progress(done, failed, running, total):
            if done >= 1 and not killed.is_set():
                os.kill(pids[0], signal.SIGKILL)
                killed.set()

        code, rows = batch(config, [str(clips)], tmp_path / "out",
                           BatchSettings(scheduler=cluster.scheduler_address), progress)
        assert killed.is_set()
        alive = list(client.run(os.getpid).values())
    assert pids[0] not in alive
    assert code == 0 and [r["status"] for r in rows] == ["passed"] * len(names), rows


def test_ctrl_c_leaves_no_half_written_clip_folder(tmp_path):
    names = ("cmu_05_01", "cmu_05_03", "cmu_05_05", "cmu_05_10", "cmu_93_03", "cmu_05_02")
    config, clips = library(tmp_path, [f"{clip_path(name)} 0 3" for name in names])
    process = splinemotion_process("batch", config, clips, "-o", tmp_path / "out",
                                   "--workers", "2", "--no-progress",
                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 180
    robot = tmp_path / "out" / "talos"
    while not (robot.is_dir() and any(p.is_dir() and not p.name.startswith(".")
                                      for p in robot.iterdir())):
        assert process.poll() is None and time.monotonic() < deadline, process.stderr.read()
        time.sleep(0.1)
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=120)
    assert process.returncode == 130, err
    for entry in robot.iterdir():  # only whole clip folders: no staged one, no lock
        assert not entry.name.startswith("."), entry
        assert sorted(p.name for p in entry.iterdir()) == ["report.json", "trajectory.npz"]


def test_the_schedule_estimate_is_the_motion_a_task_covers():
    from splinemotion.batch import cost
    from splinemotion.bvh import parse

    path = clip_path("cmu_05_02")
    clip = parse(path)
    assert cost(Clip(str(path))) == pytest.approx(clip.n_frames * clip.frame_time)
    assert cost(Clip(str(path), 2.0, 3.0)) == 3.0
    assert cost(Clip(str(path), 9.0, 3.0)) == pytest.approx(clip.n_frames * clip.frame_time
                                                           - 9.0)


def test_editing_a_robot_spec_changes_its_fingerprint(tmp_path):
    """Resuming skips a task only when its robot is the same: a bundled robot is its name,
    a spec file the digest of the spec and its URDF, so editing the spec redoes its tasks."""
    from splinemotion.batch import robot_digest
    from test_robot import spec_file

    assert robot_digest("talos") == "talos"
    path = spec_file(tmp_path)
    before = robot_digest(str(path))
    path.write_text(path.read_text() + "\n# a comment\n")
    assert robot_digest(str(path)) != before
