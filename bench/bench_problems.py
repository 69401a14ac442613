"""The problems/ constraint check at full precision: does a refactor change any result?

    python bench/bench_problems.py [--json rms.json] [--compare earlier.json]

Runs every ``problems/*.yaml`` instance with each approach through ``splinemotion run`` (no
figures or animation) and prints one markdown row per run: exit code, tracking RMS (rad, 15
significant digits), worst 1 kHz ratios, time. ``--json`` writes the RMS values; ``--compare``
reads such a file (say, written from an older checkout with ``PYTHONPATH=<it>/src``) and
prints the largest RMS difference and every run whose exit code or RMS differs by > 1e-9.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import tempfile
from pathlib import Path

import splinemotion
from splinemotion.config import load_config
from splinemotion.runs import run

REPOSITORY = Path(__file__).resolve().parents[1]
APPROACHES = ("filter", "optimization", "stream")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problems", type=Path, default=REPOSITORY / "problems")
    parser.add_argument("--json", type=Path, help="write {instance/approach: [exit, rms]}")
    parser.add_argument("--compare", type=Path, help="an earlier --json file")
    args = parser.parse_args()
    print(f"{platform.machine()}, splinemotion from {Path(splinemotion.__file__).parent}")
    print("| instance | approach | exit | RMS rad | velocity x | torque x | s |")
    print("|---|---|---|---|---|---|---|")
    found: dict[str, list] = {}
    for path in sorted(args.problems.glob("*.yaml")):
        for approach in APPROACHES:
            config = load_config(path)
            with tempfile.TemporaryDirectory() as folder:
                config.output, config.approach = folder, approach
                config.plots = config.animation = False
                code, report = run(config, echo=lambda line: None)
            rms, limits = report["tracking_error"]["rms"], report["limits_at_1kHz"]
            found[f"{path.stem}/{approach}"] = [code, rms]
            print(f"| {path.stem} | {approach} | {code} | {rms:.15g} | "
                  f"{limits['worst_velocity_ratio']:.4f} | {limits['worst_torque_ratio']:.4f} "
                  f"| {report['timings']['total_s']:.1f} |", flush=True)
    if args.json:
        args.json.write_text(json.dumps(found, indent=1))
    if args.compare:
        earlier = json.loads(args.compare.read_text())
        common = sorted(set(earlier) & set(found))
        differ = [k for k in common if earlier[k][0] != found[k][0]
                  or abs(earlier[k][1] - found[k][1]) > 1e-9]
        largest = max((abs(earlier[k][1] - found[k][1]) for k in common), default=0.0)
        print(f"\n{len(common)} runs in both; largest RMS difference {largest:.3g} rad; "
              f"{len(differ)} differ (exit code, or RMS by > 1e-9): {', '.join(differ) or '-'}")
        missing = sorted(set(earlier) ^ set(found))
        if missing:
            print(f"in one file only: {', '.join(missing)}")
        return 1 if differ or missing else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
