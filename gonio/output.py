"""The output file of a run: what would lose or mix up results is refused before anything is traced.

A run writes ``NAME.partial`` (:class:`gonio.checkpoint.TableWriter`) and
renames it ``NAME`` when complete. It refuses an output that exists (unless
overwritten), a partial file of an interrupted run (unless resumed or
overwritten), a partial file another gonio is writing, a partial file of
another scene, and an output that is one of the run's own inputs.
"""

from __future__ import annotations

import fcntl
import os
from pathlib import Path

from .checkpoint import TableWriter, partial_path
from .errors import GonioError
from .estimate import Moments
from .files import check_directory
from .scene import Scene
from .table import BRDFTable


def written_for(table: BRDFTable, scene: Scene) -> bool:
    """Whether ``table`` was simulated from ``scene`` (up to what cannot change results: threads).

    A table of ``surface.realisations = "auto"`` holds the scene it ran (the
    numbers worked out) and the scene they were worked out from; either is its scene.
    """
    key = scene.physics_key()
    scenes = [table.scene] + ([table.target_split["scene"]] if table.target_split else [])
    return any(Scene.from_toml_text(text).physics_key() == key for text in scenes)


def check_output(output: Path, scene: Scene, resume: bool, overwrite: bool) -> None:
    """Refuse, before anything is traced or written, what would lose or mix up results."""
    tmp = partial_path(output)
    for path in (output, tmp):
        if path.is_dir():
            raise GonioError(f"output {str(path)!r} is a directory; give a file name (--overwrite never replaces one)")
    check_directory(output)
    for name, source in _inputs(scene):
        if source in (output.resolve(), tmp.resolve()):
            raise GonioError(f"output {str(output)!r} is the run's {name} {str(source)!r}; choose another name")
    if held(tmp):
        raise GonioError(
            f"{str(tmp)!r} is being written by another running gonio; wait for it or choose another output"
        )
    if output.exists() and not overwrite:
        raise GonioError(f"output {str(output)!r} exists; pass --overwrite to replace it")
    if resume:
        if not tmp.exists():
            raise GonioError(f"nothing to resume: {str(tmp)!r} does not exist")
        if not written_for(BRDFTable.load(tmp), scene):
            raise GonioError(f"{str(tmp)!r} was written for a different scene; resume needs the same scene")
    elif tmp.exists() and not overwrite:
        raise GonioError(
            f"{str(tmp)!r} holds an interrupted run; pass --resume to continue it or --overwrite to start again"
        )


def _inputs(scene: Scene) -> list[tuple[str, Path]]:
    """The files a run reads: its scene and its surface's file, resolved."""
    files = []
    if not scene.source.startswith("<"):
        files.append(("scene file", Path(scene.source).resolve()))
    if scene.surface.get("path"):
        files.append(("surface file", Path(scene.surface["path"]).resolve()))
    return files


def held(path: Path) -> bool:
    """Whether another process has ``path`` open to write (HDF5 takes an exclusive lock on it, flock)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    finally:
        os.close(fd)
    return False


def open_writer(output: Path, table: BRDFTable, resume: bool, template: Moments | None) -> TableWriter:
    try:
        return TableWriter(output, table, resume=resume, moments=template)
    except OSError as err:
        raise GonioError(f"cannot write {str(partial_path(output))!r}: {err}") from None
