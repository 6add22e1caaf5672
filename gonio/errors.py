"""The one exception type users see for bad input."""


class GonioError(ValueError):
    """Bad input: a message naming what is wrong and what is allowed.

    The command line prints the message as one line and exits with code 2.
    """


class GonioWarning(UserWarning):
    """Something the user should know, though the run can go on (the CLI prints it as one line)."""
