"""The one exception type for user mistakes: the CLI prints it as one line and exits non-zero."""


class UserError(Exception):
    """A mistake in the user's input (file, field, joint, value); the message names it."""
