"""Files gonio writes besides its tables (exports, pages): checked before any work, written whole or not at all.

An output is refused, in one line and before anything is computed, if it is
a directory, if its directory cannot be written (tried for real, with a
temporary file: permissions, read-only mounts, ``/proc``), if it is one of
the files the command reads, or if it exists without ``--overwrite``. The
data goes to ``NAME.partial`` first and is renamed when whole, so a failure
leaves nothing under the name asked for.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

from .errors import GonioError


def check_directory(output: Path) -> None:
    """The output's directory exists and is writable, or can be created: its first existing ancestor can."""
    existing = output.parent
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise GonioError(f"cannot write {str(output)!r}: {str(existing)!r} is a file, not a directory")
    try:
        with tempfile.TemporaryFile(dir=existing):  # a real try: permissions, read-only mounts, /proc
            pass
    except OSError as err:
        reason = (err.strerror or str(err)).lower()
        raise GonioError(f"cannot write in {str(existing)!r} ({reason}); choose another output") from None


def beside(path: Path, suffix: str) -> Path:
    """The file beside ``path`` with ``suffix`` in place of its own; ``path`` + ``suffix`` if it has that suffix."""
    path = Path(path)
    return path.with_name(path.name + suffix) if path.suffix == suffix else path.with_suffix(suffix)


def writable(path: Path, overwrite: bool, inputs=()) -> None:
    """Refuse, before any work, an output that cannot or must not be written (see the module's text).

    ``inputs``: the files the command reads, which the output must not be.
    """
    path = Path(path)
    if path.is_dir():
        raise GonioError(f"output {str(path)!r} is a directory; give a file name")
    check_directory(path)
    for source in inputs:
        if Path(source).resolve() == path.resolve():
            raise GonioError(f"output {str(path)!r} is the table it is made from; choose another name")
    if path.exists() and not overwrite:
        raise GonioError(f"output {str(path)!r} exists; pass --overwrite to replace it")


def write_atomically(path: Path, data: bytes, overwrite: bool = False) -> None:
    """``data`` to ``path`` under a temporary name, renamed when whole: a failure leaves nothing under ``path``."""
    path = Path(path)
    writable(path, overwrite)
    tmp = path.with_name(path.name + ".partial")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_bytes(data)
        os.replace(tmp, path)
    except OSError as err:
        raise GonioError(f"cannot write {str(path)!r}: {err.strerror or err}") from None
    finally:
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)
