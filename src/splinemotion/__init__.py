"""splinemotion: captured human motion to limit-respecting humanoid upper-body B-splines."""

from splinemotion.bspline import Spline
from splinemotion.errors import UserError

__all__ = ["Spline", "UserError"]
__version__ = "0.1.0"
