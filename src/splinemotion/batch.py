"""Batches: a mocap library (clip x robot tasks) on Dask distributed.

One task per (clip, robot): the run config with its motion and robot replaced, run as
``splinemotion run`` runs it (retarget, approach, 1 kHz verify, optionally the meshes) into
``OUT/<robot>/<clip>/``, a folder written as a whole (``output.Transaction``). Only summary
rows travel back; trajectories stay on disk. A task that fails (a bad clip, limits not met,
a solver failure, its time out) is a row, never the end of the batch; a worker that dies is
replaced by its nanny and its task re-run by Dask. Re-running skips the tasks whose output
holds the same fingerprint (config, clip bytes, robot, excerpt, package version).
"""

from __future__ import annotations

import csv
import dataclasses
import glob
import hashlib
import json
import os
import threading
import time
import uuid
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from splinemotion import __version__
from splinemotion.config import MotionSource, RunConfig, load_config
from splinemotion.errors import InfeasibleError, SolverError, UserError
from splinemotion.output import atomic_file, atomic_write_json, check_target, remove_stale
from splinemotion.robot import BUILT_IN_ROBOTS, load_spec

#: Columns of summary.csv, in order.
COLUMNS = ("clip", "robot", "status", "exit", "motion_s", "compute_s", "worst_angle_excess",
           "worst_velocity_ratio", "worst_torque_ratio", "min_capsule_clearance",
           "min_mesh_distance", "rms", "rms_ratio", "relaxed", "message")
#: A task's status: ``passed`` (every limit checked holds) is the only success.
FAILURES = ("limits", "unchecked", "error", "infeasible", "solver", "crash", "timeout", "lost")


@dataclass(frozen=True)
class Clip:
    """One entry of the library: a BVH file and, from a manifest, its excerpt and robot."""

    path: str
    start: float = 0.0
    duration: float | None = None
    robot: str | None = None

    @property
    def name(self) -> str:
        return Path(self.path).stem


@dataclass(frozen=True)
class Task:
    clip: Clip
    robot: str
    output: str  # the task's folder, OUT/<robot>/<clip>
    fingerprint: str


def discover(sources: Sequence[str]) -> list[Clip]:
    """The clips of ``sources``: BVH files, folders (every ``*.bvh`` below), glob patterns,
    or manifests (any other file: one clip a line, ``path [start [duration [robot]]]``,
    ``#`` comments, paths relative to the manifest). Errors name the source and line."""
    clips: list[Clip] = []
    for source in sources:
        path = Path(source)
        if any(c in source for c in "*?["):
            found = sorted(Path(p) for p in glob.glob(source, recursive=True))
            if not found:
                raise UserError(f"{source}: the pattern matches no file")
            clips += [Clip(str(p)) for p in found if p.suffix.lower() == ".bvh"]
        elif path.is_dir():
            clips += [Clip(str(p)) for p in sorted(path.rglob("*.bvh"))]
        elif path.suffix.lower() == ".bvh":
            if not path.is_file():
                raise UserError(f"{source}: no such file")
            clips.append(Clip(str(path)))
        elif path.is_file():
            clips += _manifest(path)
        else:
            raise UserError(f"{source}: no such file or folder")
    if not clips:
        raise UserError(f"no BVH clip in {', '.join(sources)}")
    names = Counter(clip.name for clip in clips)
    twice = [name for name, count in names.items() if count > 1]
    if twice:
        paths = ", ".join(c.path for c in clips if c.name == twice[0])
        raise UserError(f"two clips named {twice[0]!r} ({paths}): their outputs would share "
                        "a folder")
    return clips


def _manifest(path: Path) -> list[Clip]:
    out = []
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"{path}: cannot read the manifest ({exc})") from None
    for number, line in enumerate(lines, 1):
        fields = line.split("#", 1)[0].split()
        if not fields:
            continue
        where = f"{path}:{number}"
        if len(fields) > 4:
            raise UserError(f"{where}: expected 'path [start [duration [robot]]]', got "
                            f"{len(fields)} fields")
        clip = (path.parent / fields[0]).resolve()
        if not clip.is_file():
            raise UserError(f"{where}: {fields[0]}: no such file")
        try:
            start = float(fields[1]) if len(fields) > 1 else 0.0
            duration = float(fields[2]) if len(fields) > 2 and fields[2] != "-" else None
        except ValueError:
            raise UserError(f"{where}: start and duration must be numbers (s)") from None
        if not (0.0 <= start < 1e6) or (duration is not None and not 0.0 < duration < 1e6):
            raise UserError(f"{where}: start must be in [0, 1e6) s and duration in (0, 1e6) s")
        robot = fields[3] if len(fields) > 3 else None
        if robot is not None:
            if robot.endswith((".yaml", ".yml")):
                robot = str((path.parent / robot).resolve())
            try:
                load_spec(robot)
            except UserError as exc:
                raise UserError(f"{where}: {exc}") from None
        out.append(Clip(str(clip), start, duration, robot))
    return out


def cost(clip: Clip) -> float:
    """A clip's expected compute, for scheduling: the seconds of motion its task covers,
    from the BVH header (``Frames`` x ``Frame Time``), 0 when the header is unreadable (the
    task then fails fast)."""
    try:
        with open(clip.path, encoding="utf-8", errors="replace") as handle:
            header = {}
            for line in handle:
                key, _, value = line.partition(":")
                if key.strip().lower() in ("frames", "frame time"):
                    header[key.strip().lower()] = float(value)
                    if len(header) == 2:
                        break
        seconds = header["frames"] * header["frame time"] - clip.start
    except (OSError, KeyError, ValueError):
        return 0.0
    return max(0.0, seconds if clip.duration is None else min(seconds, clip.duration))


def fingerprint(settings: str, clip_digest: str, clip: Clip, robot: str, meshes: bool) -> str:
    """What makes a task's output what it is: the config's settings (``settings_digest`` of
    it), the clip's bytes (``file_digest``), the robot (``robot_digest``), excerpt, the mesh
    check, the version."""
    task = json.dumps([settings, clip_digest, robot, clip.start, clip.duration, meshes,
                       __version__])
    return hashlib.sha256(task.encode()).hexdigest()


def settings_digest(config: RunConfig) -> str:
    """A digest of everything in ``config`` but its path, output and motion."""
    settings = {**dataclasses.asdict(dataclasses.replace(config, path="", output="",
                                                         motion=MotionSource())),
                "collision": str(config.collision)}
    return hashlib.sha256(json.dumps(settings, sort_keys=True, default=str).encode()
                          ).hexdigest()


def robot_digest(robot: str) -> str:
    """A bundled robot's name (its files come with the package version), or for a spec file
    a digest of the spec, its URDF and SRDF: editing any of them redoes its tasks."""
    if robot in BUILT_IN_ROBOTS:
        return robot
    spec = load_spec(robot)
    files = (robot, spec.urdf, *(() if spec.srdf is None else (spec.srdf,)))
    return hashlib.sha256("".join(file_digest(str(f)) for f in files).encode()).hexdigest()


def file_digest(path: str) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def done_row(task: Task) -> dict | None:
    """The row of a task whose output already holds its fingerprint (else None)."""
    try:
        report = json.loads((Path(task.output) / "report.json").read_text())
    except (OSError, ValueError):
        return None
    batch = report.get("batch", {})
    if batch.get("fingerprint") != task.fingerprint or "row" not in batch:
        return None
    return batch["row"]


def run_task(config: RunConfig, task: Task, batch_id: str, timeout: float | None,
             meshes: bool) -> dict:
    """Run one task (on a worker) and return its summary row, also recorded in its
    report.json with the fingerprint. Past ``timeout`` seconds the worker process ends
    itself (its nanny starts another) after leaving a marker, so that Dask's re-run of the
    task returns the timeout row at once."""
    from splinemotion.result import Result
    from splinemotion.runs import run
    from splinemotion.verify import verify

    folder = Path(task.output)
    marker = folder.with_name(f".{folder.name}.timeout")
    base = {"clip": task.clip.name, "robot": task.robot}
    if marker.is_file() and marker.read_text() == batch_id:
        marker.unlink()
        return {**base, "status": "timeout", "exit": None, "compute_s": timeout,
                "message": f"took longer than --task-timeout {timeout:g} s"}
    watchdog = None
    if timeout is not None:
        watchdog = threading.Timer(timeout, _expire, (marker, batch_id))
        watchdog.daemon = True
        watchdog.start()
    started = time.perf_counter()
    source = MotionSource(bvh=task.clip.path, start=task.clip.start,
                          duration=task.clip.duration)
    task_config = dataclasses.replace(config, robot=task.robot, motion=source,
                                      output=str(folder), animation=False)
    try:
        code, report = run(task_config, echo=lambda line: None)
        row = summary_row(report, base, code)
        if meshes and code == 0:
            check = verify(Result.load(folder / "trajectory.npz"), 1000.0, meshes=True)
            row["min_mesh_distance"] = check.summary().get("min_mesh_distance")
            if not check.passed:
                row.update(status="limits", exit=1, message="; ".join(check.failures()[:3]))
        row["compute_s"] = time.perf_counter() - started
        atomic_write_json(folder / "report.json", {
            **report, "batch": {"fingerprint": task.fingerprint, "row": row}})
    except UserError as exc:
        row = {**base, "status": "error", "exit": 2, "message": str(exc)}
    except InfeasibleError as exc:
        row = {**base, "status": "infeasible", "exit": 1, "message": str(exc)}
    except SolverError as exc:
        row = {**base, "status": "solver", "exit": 1, "message": str(exc)}
    except Exception as exc:  # a bug or a solver's failure: a row, not the batch's end
        row = {**base, "status": "crash", "exit": 1, "message": f"{type(exc).__name__}: {exc}"}
    finally:
        if watchdog is not None:
            watchdog.cancel()
    row.setdefault("compute_s", time.perf_counter() - started)
    return row


def _expire(marker: Path, batch_id: str) -> None:
    marker.parent.mkdir(parents=True, exist_ok=True)
    marker.write_text(batch_id)
    os._exit(70)  # the nanny restarts the worker; the scheduler re-runs the task


def summary_row(report: dict, base: dict, code: int) -> dict:
    """A task's row from its report.json content and the run's exit code."""
    limits, tracking = report["limits_at_1kHz"], report["tracking_error"]
    details = report.get(report["approach"], {})
    relaxed = details.get("relaxed_steps", details.get("relaxed", 0))
    row = {**base, "status": "passed", "exit": code, "motion_s": report["motion_s"],
           "worst_angle_excess": limits["worst_angle_excess"],
           "worst_velocity_ratio": limits["worst_velocity_ratio"],
           "worst_torque_ratio": limits["worst_torque_ratio"],
           "min_capsule_clearance": limits.get("min_capsule_clearance"),
           "min_mesh_distance": None, "rms": tracking["rms"], "rms_ratio": tracking.get("ratio"),
           "relaxed": len(relaxed) if isinstance(relaxed, list) else relaxed, "message": ""}
    if code != 0:
        row.update(status="limits", message="; ".join(limits["failures"][:3]))
    elif not limits["complete"]:
        row.update(status="unchecked", message="; ".join(
            f"{k} {v}" for k, v in limits["not_checked"].items()))
    return row


@dataclass
class BatchSettings:
    robots: tuple[str, ...] | None = None  # None: each clip's manifest robot or the config's
    workers: int | None = None  # local workers (None: one per core)
    scheduler: str | None = None  # an existing cluster's address instead
    timeout: float | None = None  # s per task
    meshes: bool = False
    force: bool = False


def tasks_of(config: RunConfig, clips: Sequence[Clip], output: Path,
             settings: BatchSettings) -> list[Task]:
    out, digest, robots = [], settings_digest(config), {}
    for clip in clips:
        clip_digest = file_digest(clip.path)  # (each clip read once, whatever the robots)
        for robot in settings.robots or (clip.robot or config.robot,):
            if robot not in robots:  # (each robot's files read once)
                robots[robot] = (load_spec(robot).name, robot_digest(robot))
            name, robot_id = robots[robot]
            out.append(Task(clip, robot, str(output / name / clip.name),
                            fingerprint(digest, clip_digest, clip, robot_id, settings.meshes)))
    return out


def batch(config_path: str | Path, sources: Sequence[str], output: str | Path,
          settings: BatchSettings | None = None,
          progress: Callable[[int, int, int, int], None] | None = None
          ) -> tuple[int, list[dict]]:
    """Run the batch; returns (exit code, rows). ``progress(done, failed, running, total)``
    is called as tasks end. Writes ``OUT/summary.csv``, ``summary.json``, ``summary.png``."""
    import dask
    from distributed import Client, LocalCluster, as_completed

    settings = settings or BatchSettings()
    config = load_config(config_path)
    for robot in settings.robots or ():
        try:
            load_spec(robot)
        except UserError as exc:
            raise UserError(f"--robots: {exc}") from None
    output = check_target(output, folder=True).absolute()
    tasks = tasks_of(config, discover(sources), output, settings)
    for robot_folder in {Path(task.output).parent for task in tasks}:
        remove_stale(robot_folder)  # what a killed earlier batch left staged
    rows: dict[int, dict] = {}
    todo = []
    for n, task in enumerate(tasks):
        row = None if settings.force else done_row(task)
        if row is not None and row.get("status") == "passed":
            rows[n] = row
        else:
            todo.append(n)
    batch_id = uuid.uuid4().hex
    failed = sum(r["status"] != "passed" for r in rows.values())
    if progress:
        progress(len(rows), failed, 0, len(tasks))
    if todo:
        for key in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ.setdefault(key, "1")  # one thread per worker: the workers are the cores
        # a task goes to a worker only when it is free (queued on the scheduler, not behind
        # another task on a busy worker while another idles: measured, 76 -> 95 % busy)
        with dask.config.set({"distributed.scheduler.worker-saturation": 1.0}):
            cluster = None if settings.scheduler else LocalCluster(
                n_workers=settings.workers or os.cpu_count() or 1, threads_per_worker=1,
                processes=True, dashboard_address=None)
        try:
            with Client(settings.scheduler or cluster) as client:
                # the longest first (their length in frames as the estimate), so that no
                # long task starts last while the other workers idle; keys of one task
                # group ("run_task"), which the scheduler queues as such
                futures = {client.submit(run_task, config, tasks[n], batch_id,
                                         settings.timeout, settings.meshes, pure=False,
                                         priority=cost(tasks[n].clip),
                                         key=f"run_task-{tasks[n].robot}/{tasks[n].clip.name}-"
                                         f"{batch_id[:8]}"): n for n in todo}
                for future in as_completed(futures):
                    n = futures[future]
                    try:
                        rows[n] = future.result()
                    except Exception as exc:  # the task's workers kept dying (KilledWorker)
                        rows[n] = {"clip": tasks[n].clip.name, "robot": tasks[n].robot,
                                   "status": "lost", "exit": None,
                                   "message": f"{type(exc).__name__}: {exc}"}
                    failed += rows[n]["status"] != "passed"
                    if progress:
                        progress(len(rows), failed, len(tasks) - len(rows), len(tasks))
        finally:
            if cluster is not None:
                cluster.close()
            for robot_folder in {Path(task.output).parent for task in tasks}:
                for marker in robot_folder.glob(".*.timeout"):
                    marker.unlink(missing_ok=True)
                remove_stale(robot_folder)
    ordered = [{column: rows[n].get(column) for column in COLUMNS} for n in range(len(tasks))]
    write_summary(output, ordered)
    counts = Counter(row["status"] for row in ordered if row["status"] != "passed")
    return (0 if not counts else 1), ordered


def write_summary(output: Path, rows: list[dict]) -> None:
    """``summary.csv``, ``summary.json`` and ``summary.png`` in ``output``."""
    output.mkdir(parents=True, exist_ok=True)
    atomic_write_json(output / "summary.json", {"tasks": rows})
    with atomic_file(output / "summary.csv") as tmp, open(tmp, "w", newline="") as handle:
        writer = csv.DictWriter(handle, COLUMNS)
        writer.writeheader()
        writer.writerows(rows)
    from splinemotion.batch_plot import summary_figure

    summary_figure(rows, output / "summary.png")
