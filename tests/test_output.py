"""Outputs as transactions, with real processes: umask, whole-folder replacement, a lock a
second process is refused by, SIGTERM / SIGINT in the middle of a run, a closed stdout."""

from __future__ import annotations

import hashlib
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import splinemotion_process
from splinemotion.errors import UserError
from splinemotion.output import Transaction, atomic_write_json, check_target

CONFIG = ("robot: talos\nmotion: {bvh: bundled, duration: 1.5}\nretarget: {mode: raw}\n"
          "collision: none\napproach: filter\nplots: true\nanimation: false\noutput: out\n")


def tree(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            if p.is_file() else "dir" for p in sorted(folder.rglob("*"))}


def cli(*args, **kwargs) -> subprocess.Popen:
    return splinemotion_process(*args, stderr=subprocess.PIPE, **kwargs)


@pytest.mark.parametrize("umask, mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_files_and_folders_get_the_users_umask(tmp_path, umask, mode):
    previous = os.umask(umask)
    try:
        atomic_write_json(tmp_path / "a.json", {"x": 1})
        with Transaction() as out:
            (out.folder(tmp_path / "run") / "report.json").write_text("{}")
    finally:
        os.umask(previous)
    assert (tmp_path / "a.json").stat().st_mode & 0o777 == mode
    assert (tmp_path / "run").stat().st_mode & 0o777 == mode | (mode & 0o444) >> 2


def test_a_folder_is_replaced_as_a_whole_and_a_failure_changes_nothing(tmp_path):
    run = tmp_path / "run"
    (run / "figures").mkdir(parents=True)
    (run / "figures" / "old.png").write_text("old figure")
    (run / "report.json").write_text("old")
    with Transaction() as out:
        staged = out.folder(run)
        (staged / "report.json").write_text("new")
        assert (run / "report.json").read_text() == "old"  # nothing visible before the end
    assert tree(run) == {"report.json": hashlib.sha256(b"new").hexdigest()}
    before = tree(tmp_path)
    with pytest.raises(RuntimeError), Transaction() as out:
        (out.folder(run) / "report.json").write_text("newer")
        (out.file(tmp_path / "t.npz")).write_bytes(b"partial")
        raise RuntimeError("the computation failed")
    assert tree(tmp_path) == before  # no temporary, no lock file, the old folder


def test_target_checks(tmp_path):
    (tmp_path / "file").write_text("x")
    for target, folder, message in ((tmp_path / "file" / "x.npz", False, "is a file"),
                                    (tmp_path, False, "is a folder"),
                                    (tmp_path / "file", True, "not a folder"),
                                    (Path("/dev/null"), False, "device"),
                                    (tmp_path / ("x" * 240), False, "too long")):
        with pytest.raises(UserError, match=message):
            check_target(target, folder)
    assert check_target(tmp_path / "new" / "deeper" / "x.npz") == tmp_path / "new/deeper/x.npz"


def test_a_second_process_is_refused_while_the_first_holds_the_folder(tmp_path):
    holder = subprocess.Popen([sys.executable, "-c", (
        "import sys, time\nfrom splinemotion.output import Transaction\n"
        f"with Transaction() as out:\n    out.folder({str(tmp_path / 'run')!r})\n"
        "    print('holding', flush=True)\n    time.sleep(30)\n")], stdout=subprocess.PIPE,
        text=True)
    try:
        assert holder.stdout.readline().strip() == "holding"
        with pytest.raises(UserError, match="in use by another splinemotion run"), \
                Transaction() as out:
            out.folder(tmp_path / "run")
    finally:
        holder.kill()
        holder.wait()
    with Transaction() as out:  # a killed holder's lock is gone with its process
        out.folder(tmp_path / "run")
    assert (tmp_path / "run").is_dir()


def wait_for_staging(folder: Path, process: subprocess.Popen, seconds: float = 60.0) -> None:
    """Until ``process`` has staged its output folder beside ``folder`` (it is computing)."""
    deadline = time.monotonic() + seconds
    while not list(folder.parent.glob(f".{folder.name}.*.tmp")):
        assert process.poll() is None, process.stderr.read()
        assert time.monotonic() < deadline
        time.sleep(0.05)


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory) -> Path:
    """A folder with run.yaml and the output of a whole run of it (out/, figures included)."""
    folder = tmp_path_factory.mktemp("finished")
    (folder / "run.yaml").write_text(CONFIG)
    first = cli("run", folder / "run.yaml")
    _, err = first.communicate(timeout=300)
    assert first.returncode == 0, err
    return folder


@pytest.mark.parametrize("sent", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_mid_run_leaves_the_previous_output_and_no_temporary_file(
        finished_run, tmp_path, sent):
    shutil.copytree(finished_run, tmp_path, dirs_exist_ok=True)
    config = tmp_path / "run.yaml"
    before = tree(tmp_path)
    assert "out/figures/summary.png" in before
    second = cli("run", config)
    wait_for_staging(tmp_path / "out", second)
    time.sleep(0.5)
    second.send_signal(sent)
    _, err = second.communicate(timeout=60)
    assert second.returncode == 130, err
    assert err.strip().splitlines() == [
        "splinemotion: interrupted; nothing written (earlier outputs are intact)"]
    assert tree(tmp_path) == before


def test_two_runs_into_one_folder_one_is_refused(tmp_path):
    """The first streams at the clip's own pace (5 s), so the second surely starts while it
    runs: it is refused at once, the first finishes and writes its outputs."""
    result = tmp_path / "out" / "trajectory.npz"
    first = cli("stream", "--duration", "5", "--mode", "raw", "--pace", "realtime",
                "--commands", tmp_path / "out" / "commands.csv", "--result", result)
    deadline = time.monotonic() + 120
    while not list((tmp_path / "out").glob(".trajectory.npz.*.tmp.npz")):
        assert first.poll() is None and time.monotonic() < deadline, first.stderr.read()
        time.sleep(0.05)
    second = cli("stream", "--duration", "1", "--mode", "raw", "--result", result)
    _, err = second.communicate(timeout=120)
    assert second.returncode == 2
    assert err.strip().splitlines() == [
        f"splinemotion: error: {result}: in use by another splinemotion run "
        "(wait for it to finish)"]
    _, err = first.communicate(timeout=300)
    assert first.returncode == 0, err
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [
        "commands.csv", "stream_report.json", "trajectory.npz"]


def test_a_closed_stdout_ends_the_stream_quietly_and_writes_no_result(tmp_path):
    stream = cli("stream", "--duration", "1", "--mode", "raw", "--commands", "-", "--result",
                 tmp_path / "t.npz", stdout=subprocess.PIPE)
    assert stream.stdout.readline().startswith("time,final_at,")
    stream.stdout.close()  # the reader went away (e.g. `| head -1`)
    err = stream.stderr.read()
    assert stream.wait(timeout=120) == 141
    assert err == ""
    assert list(tmp_path.iterdir()) == []
