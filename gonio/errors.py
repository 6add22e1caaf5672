"""The one exception type users see for bad input, and the checks of numbers that raise it."""

import numpy as np


class GonioError(ValueError):
    """Bad input: a message naming what is wrong and what is allowed.

    The command line prints the message as one line and exits with code 2.
    """


class StorageError(Exception):
    """The machine around gonio failed to store a file: no space, quota, file too large, I/O error.

    The command line prints the message (the file, the cause, what became of
    the run's checkpoint) as one line and exits with code 3.
    """


class Interrupted(KeyboardInterrupt):
    """A run stopped by a signal: Ctrl-C (SIGINT) or a scheduler's SIGTERM. The exit code is 128 + the signal."""

    def __init__(self, signum: int = 2):
        super().__init__(signum)
        self.signum = int(signum)

    @property
    def exit_code(self) -> int:
        return 128 + self.signum


class GonioWarning(UserWarning):
    """Something the user should know, though the run can go on (the CLI prints it as one line)."""


def _number(value) -> bool:
    return not isinstance(value, bool) and np.isscalar(value) and bool(np.isfinite(value))


def finite_number(value, name: str) -> float:
    """``value`` as a float, or a GonioError naming ``name`` if it is not a finite number."""
    if not _number(value):
        raise GonioError(f"{name} = {value!r}: must be a finite number")
    return float(value)


def positive(value, name: str) -> float:
    """``value`` as a float, or a GonioError naming ``name`` if it is not a finite number > 0."""
    if not (_number(value) and value > 0):
        raise GonioError(f"{name} = {value!r}: must be a positive number")
    return float(value)


def non_negative(value, name: str) -> float:
    """``value`` as a float, or a GonioError naming ``name`` if it is not a finite number >= 0."""
    if not (_number(value) and value >= 0):
        raise GonioError(f"{name} = {value!r}: must be a non-negative number")
    return float(value)
