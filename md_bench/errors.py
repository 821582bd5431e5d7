"""The one exception type for user mistakes: the CLI prints it on one line and exits with code 2."""

__all__ = ["UserError"]


class UserError(Exception):
    """A mistake in what the user asked for (a name, a value, a path), not a bug.

    The message is one line saying what was wrong and what is allowed.
    """
