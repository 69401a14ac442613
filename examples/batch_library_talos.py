"""A library of clips on Dask: every clip x robot one verified run, a summary table.

    python examples/batch_library_talos.py CLIP.bvh... [-o batch_out] [--workers 2]
        [--seconds 1.5]

Each clip's first ``--seconds`` through ``configs/talos_filter.yaml``'s settings; the batch
resumes where it stopped when run again with the same output folder.
"""

import argparse
import csv
from pathlib import Path

from splinemotion.batch import BatchSettings, batch


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("clips", nargs="+", help="BVH files")
    parser.add_argument("-o", "--output", default="batch_out")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seconds", type=float, default=1.5)
    args = parser.parse_args()

    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    config = out / "config.yaml"  # the run settings every task uses
    config.write_text("robot: talos\nmotion: {bvh: bundled}  # (each task reads its clip)\n"
                      "approach: filter\nplots: false\nanimation: false\noutput: unused\n")
    manifest = out / "clips.txt"  # a manifest: one clip per line, with its excerpt
    manifest.write_text("".join(f"{Path(c).resolve()} 0 {args.seconds}\n" for c in args.clips))

    code, _ = batch(config, [str(manifest)], out / "runs", BatchSettings(workers=args.workers))
    with open(out / "runs" / "summary.csv") as handle:
        for row in csv.DictReader(handle):
            print(f"{row['clip']:>12} {row['robot']:>6} {row['status']:>8} "
                  f"RMS {float(row['rms']):.3f} rad")
    return code


if __name__ == "__main__":  # (Dask's worker processes import this file: run only here)
    raise SystemExit(main())
