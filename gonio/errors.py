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

    @classmethod
    def of(cls, stop) -> "Interrupted":
        """The exception a run stopped by ``stop`` (a threading.Event) ends with: the signal that set it, or SIGINT."""
        return cls(getattr(stop, "signum", 2))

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


def positive_pair(value, name: str) -> tuple[float, float]:
    """A scalar or a two-element sequence as a pair of positive floats."""
    values = np.atleast_1d(np.asarray(value, dtype=float))
    if values.shape not in ((1,), (2,)) or not np.all(np.isfinite(values)) or np.any(values <= 0):
        raise GonioError(f"{name} = {value!r}: must be a positive number or a pair [x, y] of them")
    return (float(values[0]), float(values[-1]))


def grid_shape(resolution, name: str = "resolution") -> tuple[int, int]:
    """``resolution`` (samples per side, or ``[nx, ny]``) as ``(ny, nx)``."""
    values = np.atleast_1d(np.asarray(resolution))
    if values.shape not in ((1,), (2,)) or values.dtype.kind not in "iu" or np.any(values < 2):
        raise GonioError(f"{name} = {resolution!r}: must be an integer >= 2 or a pair [nx, ny] of them")
    nx, ny = int(values[0]), int(values[-1])
    return ny, nx
