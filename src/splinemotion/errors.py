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


class UserError(SplinemotionError):
    """A mistake in the user's input (file, field, joint, value); the message names it."""


class InfeasibleError(SplinemotionError):
    """The limits leave no motion that satisfies them; the message names the limit and
    where (frame, time, pair)."""


class SolverError(SplinemotionError):
    """A numerical solver failed; the message names the solver and its status."""


#: The CLI's exit code for each kind (a subclass takes its nearest listed base's).
EXIT_CODES: dict[type[SplinemotionError], int] = {UserError: 2, InfeasibleError: 1,
                                                   SolverError: 1}


def exit_code(error: SplinemotionError) -> int:
    """The CLI's exit code for ``error`` (see ``EXIT_CODES``; another kind: 1)."""
    for kind in type(error).__mro__:
        if kind in EXIT_CODES:
            return EXIT_CODES[kind]
    return 1
