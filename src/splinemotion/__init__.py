"""splinemotion: captured human motion to limit-respecting humanoid upper-body B-splines."""

import os

from threadpoolctl import threadpool_limits

# OpenBLAS's threads cost more than they save on this project's small banded and dense
# systems (the banded Cholesky of 10 s of motion: 2.4 ms on one thread, 5.7 ms on two; MUMPS
# in IPOPT: 2.4 s of 5.9 in system time on a 5 s clip; the horizon limiter, whose windows
# make many small products: 45 s against 9.7 s for 2 s of CMU 05_10 on Talos): one thread
# unless the user set OPENBLAS_NUM_THREADS. The variable covers the BLAS libraries loaded
# from now on, threadpoolctl those already loaded (numpy imported before splinemotion).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
threadpool_limits(int(os.environ["OPENBLAS_NUM_THREADS"]) if
                  os.environ["OPENBLAS_NUM_THREADS"].isdigit() else 1, user_api="blas")

from splinemotion.bspline import Spline  # noqa: E402
from splinemotion.errors import UserError  # noqa: E402

__all__ = ["Spline", "UserError"]
__version__ = "0.1.0"
