"""Batch throughput on Dask: the shared clips x robots with 1 and 2 local workers and against
a separately started cluster (`dask scheduler` + two `dask worker` processes on localhost).

    python bench/bench_batch.py [--clips DIR] [--robots talos romeo g1] [--approach filter]
                                [--check-single]

Prints one markdown row per setting: tasks, wall time (cluster start included), clips per
minute, the speed-up against one worker and the share of the wall time the workers spent in
tasks (their summed compute over workers x wall: robust to the machine's speed drifting
between settings); checks that every setting's summary rows agree
(status, RMS to 1e-9); with --check-single also that each row equals the single-clip
`splinemotion run` of the same clip and robot. Then an estimate for the whole CMU library
(2,500 clips) on 1, 8 and 64 machines of this one's cores, from the measured cost per task.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from splinemotion.batch import BatchSettings, batch, summary_row
from splinemotion.config import load_config
from splinemotion.runs import run

ROOT = Path(__file__).resolve().parents[1]
LIBRARY = 2500  # clips in the CMU database
COMPARED = ("rms", "rms_ratio", "worst_angle_excess", "worst_velocity_ratio",
            "worst_torque_ratio", "min_capsule_clearance")


def config_file(folder: Path, approach: str) -> Path:
    path = folder / "run.yaml"
    path.write_text(f"robot: talos\nmotion: {{bvh: bundled}}\napproach: {approach}\n"
                    "plots: false\nanimation: false\noutput: unused\n")
    return path


def external_cluster(folder: Path) -> tuple[str, list[subprocess.Popen]]:
    """`dask scheduler` and two single-threaded `dask worker` processes, as on machines."""
    address_file = folder / "scheduler.json"
    queued = {**os.environ, "DASK_DISTRIBUTED__SCHEDULER__WORKER_SATURATION": "1.0"}
    processes = [subprocess.Popen(["dask", "scheduler", "--port", "0", "--no-dashboard",
                                   "--scheduler-file", str(address_file)],
                                  stderr=subprocess.DEVNULL, env=queued)]
    deadline = time.monotonic() + 60
    while not address_file.exists():
        assert time.monotonic() < deadline, "the scheduler did not start"
        time.sleep(0.1)
    for _ in range(2):
        processes.append(subprocess.Popen(["dask", "worker", "--nthreads", "1",
                                           "--no-dashboard", "--scheduler-file",
                                           str(address_file)], stderr=subprocess.DEVNULL))
    import json

    return json.loads(address_file.read_text())["address"], processes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clips", default=str(ROOT / "data/mocap"))
    parser.add_argument("--robots", nargs="+", default=["talos", "romeo", "g1"])
    parser.add_argument("--approach", default="filter", choices=("filter", "optimization",
                                                                 "stream"))
    parser.add_argument("--check-single", action="store_true")
    parser.add_argument("--two-workers-only", action="store_true",
                        help="only the 2 local workers' row (e.g. with --check-single)")
    args = parser.parse_args()
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python "
          f"{platform.python_version()}; approach {args.approach}, robots "
          f"{' '.join(args.robots)}, clips in {args.clips}\n")
    print("| setting | tasks | passed | wall [s] | clips x robots per minute | speed-up | "
          "workers busy |")
    print("|---|---|---|---|---|---|---|")
    results: dict[str, list[dict]] = {}
    walls: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as scratch:
        folder = Path(scratch)
        config = config_file(folder, args.approach)
        settings = {"1 local worker": BatchSettings(tuple(args.robots), workers=1),
                    "2 local workers": BatchSettings(tuple(args.robots), workers=2)}
        grid = [*settings.items(), ("dask scheduler + 2 dask worker", None)]
        if args.two_workers_only:
            grid = [("2 local workers", settings["2 local workers"])]
        for name, batch_settings in grid:
            processes: list[subprocess.Popen] = []
            if batch_settings is None:
                address, processes = external_cluster(folder)
                batch_settings = BatchSettings(tuple(args.robots), scheduler=address)
            started = time.perf_counter()
            _, rows = batch(config, [args.clips], folder / name.replace(" ", "_"),
                               batch_settings)
            wall = time.perf_counter() - started
            for process in processes:
                process.terminate()
                process.wait()
            results[name], walls[name] = rows, wall
            passed = sum(r["status"] == "passed" for r in rows)
            workers = 1 if name.startswith("1 ") else 2
            busy = sum(r["compute_s"] or 0.0 for r in rows) / (workers * wall)
            speed_up = (f"{walls['1 local worker'] / wall:.2f}x" if "1 local worker" in walls
                        else "-")
            print(f"| {name} | {len(rows)} | {passed} | {wall:.1f} | "
                  f"{60 * len(rows) / wall:.1f} | {speed_up} | {100 * busy:.0f} % |",
                  flush=True)
        reference = next(iter(results.values()))
        for name, rows in results.items():
            for mine, theirs in zip(rows, reference):
                assert (mine["clip"], mine["robot"], mine["status"]) == \
                    (theirs["clip"], theirs["robot"], theirs["status"]), name
                assert abs(mine["rms"] - theirs["rms"]) <= 1e-9, (name, mine["clip"])
        print("\nevery setting's rows agree (status, RMS to 1e-9); not passed:")
        for row in reference:
            if row["status"] != "passed":
                print(f"- {row['robot']}/{row['clip']}: {row['status']}: {row['message']}")
        if args.check_single:
            for row in reference:
                single = load_config(config)
                single.robot, single.output = row["robot"], str(folder / "single")
                single.motion.bvh = str(Path(args.clips) / f"{row['clip']}.bvh")
                code, report = run(single, echo=lambda line: None)
                alone = summary_row(report, {}, code)
                assert (alone["status"], alone["exit"]) == (row["status"], row["exit"]), row
                for key in COMPARED:
                    assert (alone[key] is None) == (row[key] is None), (key, row)
                    assert alone[key] is None or abs(alone[key] - row[key]) <= 1e-9, (key, row)
            print("each row equals the single-clip `splinemotion run` (status, exit, RMS and "
                  "every limit's ratio to 1e-9)")
        per_task = sum(r["compute_s"] for r in reference) / len(reference)
        cores = os.cpu_count() or 1
        print(f"\nmeasured compute per task {per_task:.1f} s (one core); the CMU library "
              f"({LIBRARY} clips) x {len(args.robots)} robots at that cost:")
        for machines in (1, 8, 64):
            hours = LIBRARY * len(args.robots) * per_task / (machines * cores) / 3600
            print(f"- {machines} machine(s) of {cores} cores: {hours:.1f} h")


if __name__ == "__main__":
    sys.exit(main())
