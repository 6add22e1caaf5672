"""The one exception type users see for bad input."""


class GonioError(ValueError):
    """Bad input: a message naming what is wrong and what is allowed.

    The command line prints the message as one line and exits with code 2.
    """
