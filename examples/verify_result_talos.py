"""Re-check a result file independently (Pinocchio's numeric algorithms at 1 kHz, and the
URDF's collision meshes) and print how close it stays to the performer.

    python examples/verify_result_talos.py trajectory.npz [--meshes]

Exit 0: every limit checked holds; 1: one does not; 3: something could not be checked.
"""

import argparse

from splinemotion.result import Result
from splinemotion.verify import fidelity_table, verify

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("result", help="a trajectory.npz (e.g. from retarget_filter_talos.py)")
parser.add_argument("--meshes", action="store_true", help="also the collision meshes")
args = parser.parse_args()

result = Result.load(args.result)  # a malformed file is a UserError naming the field
check = verify(result, rate=1000.0, meshes=args.meshes)
print(fidelity_table(result))
print(check.table())
raise SystemExit(0 if check.passed and check.complete else 1 if not check.passed else 3)
