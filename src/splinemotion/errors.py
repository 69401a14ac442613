"""The exceptions splinemotion raises on purpose; the CLI prints each as one line.

``SplinemotionError`` is the root, so a caller can catch everything the toolkit means to say:

- ``UserError``: a mistake in the input (file, field, joint, value); the message names it.
  CLI exit 2.
- ``InfeasibleError``: the input is well formed but the limits leave no motion; the message
  says which limit and where. CLI exit 1.
- ``SolverError``: a numerical solver gave up (DAQP, IPOPT, the interior point); the message
  says which and its status. CLI exit 1.
"""


class SplinemotionError(Exception):
    """What splinemotion raises on purpose (never a bug's traceback)."""

    exit_code = 1  # the CLI's


class UserError(SplinemotionError):
    """A mistake in the user's input (file, field, joint, value); the message names it."""

    exit_code = 2


class InfeasibleError(SplinemotionError):
    """The limits leave no motion that satisfies them; the message names the limit and
    where (frame, time, pair)."""


class SolverError(SplinemotionError):
    """A numerical solver failed; the message names the solver and its status."""
