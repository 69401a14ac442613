"""splinemotion: captured human motion to limit-respecting humanoid upper-body B-splines."""

import os

# OpenBLAS's threads cost more than they save on this project's small banded and dense
# systems (the banded Cholesky of 10 s of motion: 2.4 ms on one thread, 5.7 ms on two; MUMPS
# in IPOPT: 2.4 s of 5.9 in system time on a 5 s clip): one thread unless the user set it.
# Only effective when splinemotion is imported before numpy loads OpenBLAS.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from splinemotion.bspline import Spline  # noqa: E402
from splinemotion.errors import UserError  # noqa: E402

__all__ = ["Spline", "UserError"]
__version__ = "0.1.0"
