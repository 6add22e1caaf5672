"""The file a run writes as it goes: ``NAME.partial``, cell by cell, then the table at ``NAME``.

Files are written under a temporary name (``NAME.partial``), one incident
cell at a time with ``/stats/done`` marking finished cells, and given their
final name only when complete: an interrupted run loses at most the cells in
flight and can be resumed, even after SIGKILL. The partial file is laid out
so that a kill at any instant leaves it readable: every dataset is
contiguous and written in full when the file is created, so adding a cell
only overwrites raw data in place (no HDF5 metadata changes), and a cell's
``done`` flag is written after its data is flushed. A complete table is then
copied to its final name chunked and compressed (§7), through a staging name
and an atomic rename.

Every ``table`` here is a :class:`gonio.table.BRDFTable` (which imports this
module to save itself; read through its attributes, never imported back).
"""

from __future__ import annotations

import contextlib
import json
import os
import resource
import shutil
from pathlib import Path

import h5py
import numpy as np

from .errors import StorageError

FORMAT = "gonio.brdf"  # the root attribute format of a table file (DESIGN §7)
FORMAT_VERSION = 1


def partial_path(path: Path | str) -> Path:
    """Where a table is written until it is complete."""
    path = Path(path)
    return path.with_name(path.name + ".partial")


def _compact(src: h5py.File, dst: h5py.File, table=None) -> None:
    """Copy a partial file into ``dst`` with the §7 storage: per-incident-cell chunks, gzip.

    ``table``: a table whose estimates were pooled once every cell was in
    (:func:`gonio.pooling.pool`): its per-cell arrays replace the partial
    file's, whose own values are kept under ``/unpooled``.
    """
    dst.attrs.update(src.attrs)
    replaced = {} if table is None or not table.pooling else _per_cell(table)
    if replaced:
        dst.attrs["pooling"] = json.dumps(table.pooling)
    for name in ("channels", "incident", "outgoing"):
        src.copy(src[name], dst, name=name)

    def store(name, values):
        # Per-cell rows of /brdf and by_bounce are chunked one incident cell each; small books stay plain.
        extra = {}
        if values.ndim >= 3:
            cell = (values.shape[0], 1) if name.startswith("surface_batches") else (1,)  # batches: (G, n_in, ...)
            chunks = (*cell, *values.shape[len(cell) :])
            extra = dict(chunks=chunks, compression="gzip", compression_opts=4, shuffle=True)
        dst.create_dataset(name, data=values, **extra)

    def copy(name, obj):
        if not isinstance(obj, h5py.Dataset) or name.startswith(("channels", "incident", "outgoing", "accumulated")):
            return
        store(name, replaced.pop(name) if name in replaced else obj[()])

    src.visititems(copy)
    for name, values in replaced.items():  # what pooling added: the unpooled estimates, the images per bin
        store(name, values)


class TableWriter:
    """Writes a table to ``NAME.partial`` cell by cell; :meth:`finish` puts it at ``NAME``.

    Open an existing partial file with ``resume=True`` to add cells to it.
    Used as a context manager: leaving it without :meth:`finish` keeps the
    partial file (for ``--resume``) and never touches ``NAME``. ``moments``:
    for a run with realisations, a :class:`gonio.estimate.Moments` of the
    shapes a cell's sums have; the file then keeps, per cell, the sums of the
    realisations it has in two slots (``/accumulated``, dropped from the
    final table).
    """

    def __init__(self, path: Path | str, table, resume: bool = False, moments=None):
        self.path = Path(path)
        self.tmp = partial_path(self.path)
        if resume:
            self.file = h5py.File(self.tmp, "r+")
            self.moments = moments
            return
        self.tmp.parent.mkdir(parents=True, exist_ok=True)
        per_cell = _per_cell(table)
        with h5py.File(f"{self.tmp}.sizing", "w", driver="core", backing_store=False) as trial:
            _layout(trial, table, per_cell, moments)  # the same file in memory: its exact size
            size = trial.id.get_filesize()
        room(self.tmp, size, "nothing was written")
        self.moments = moments  # the shapes of a cell's sums
        try:
            self.file = h5py.File(self.tmp, "w")
            _layout(self.file, table, per_cell, moments)
            self.file.flush()
        except OSError as err:
            self.close()
            self.tmp.unlink(missing_ok=True)
            raise StorageError(f"cannot write {str(self.tmp)!r}: {cause(err)}; nothing was kept") from None

    def done(self) -> np.ndarray:
        """``/stats/done`` of the file being written."""
        return self.file["stats/done"][()]

    def read_cell(self, table, i: int) -> None:
        """Copy incident cell ``i`` from the file into ``table`` (for resume)."""
        f = self.file
        for name, values in _per_cell(table).items():
            if name.startswith("surface_batches/"):
                values[:, i] = f[name][:, i]
            else:
                values[i] = f[name][i]
        for name in table.stats:
            table.stats[name][i] = f["stats"][name][i]

    def write_cell(self, table, i: int) -> None:
        """Store incident cell ``i`` of ``table``, flush it, then mark it done (a kill between leaves it not done)."""
        try:
            self._write_cell(table, i)
        except OSError as err:
            raise StorageError(
                f"cannot write {str(self.tmp)!r}: {cause(err)}; cell {i} is not marked done, the cells before it are "
                "kept: make room and rerun with --resume"
            ) from None

    def _write_cell(self, table, i: int) -> None:
        f = self.file
        for name, values in _per_cell(table).items():
            axis = 1 if name.startswith("surface_batches/") else 0
            _put(f[name], axis, i, values[:, i] if axis else values[i])
        for name, values in table.stats.items():
            if name != "done":
                _put(f["stats"][name], 0, i, values[i])
        f.flush()
        f["stats/done"][i] = True
        f.flush()

    def folded(self) -> np.ndarray:
        """Realisations already added into each cell's sums (``/accumulated/folded``). ``(n_in,) int``"""
        return self.file["accumulated/folded"][()]

    def write_moments(self, i: int, realisations: int, moments) -> None:
        """Cell ``i``'s sums over its first ``realisations``: into the slot not in use, flushed, then the count.

        The slot is ``realisations % 2``, so the sums the count names stay
        whole until the new ones are: a kill at any instant leaves one or the other.
        """
        f, slot = self.file, realisations % 2
        _put(f["accumulated/sums"], (0, 1), (slot, i), moments.vector())
        f.flush()
        f["accumulated/folded"][i] = realisations
        f.flush()

    def read_moments(self, i: int):
        """Cell ``i``'s sums as :meth:`write_moments` last wrote them."""
        f = self.file
        slot = int(f["accumulated/folded"][i]) % 2
        return self.moments.from_vector(f["accumulated/sums"][slot, i])

    def finish(self, complete: bool = True, pooled=None) -> None:
        """Copy the table, chunked and compressed, to its final name (atomically); drop the partial file.

        ``pooled``: the table, pooled over the material's symmetries once
        complete: its estimates go to the final file (:func:`_compact`); the
        partial file keeps the estimates of each cell pair alone to the end.

        The copy is at most the partial file's size; without room for it the
        copy is not begun (HDF5 may crash closing a file whose writes failed),
        and the partial file stays, whole, for ``--resume``.
        """
        self.file.close()
        staging = self.path.with_name(self.path.name + ".staging")
        kept = f"every cell is kept in {str(self.tmp)!r}: make room and rerun with --resume"
        room(staging, self.tmp.stat().st_size, kept)
        try:
            with h5py.File(self.tmp, "r") as src, h5py.File(staging, "w") as dst:
                _compact(src, dst, pooled)
                dst.attrs["complete"] = bool(complete)
            os.replace(staging, self.path)
        except OSError as err:
            staging.unlink(missing_ok=True)
            raise StorageError(f"cannot write {str(staging)!r}: {cause(err)}; {kept}") from None
        os.remove(self.tmp)

    def close(self) -> None:
        """Close the file if still open; an unfinished file stays as ``NAME.partial``."""
        file = getattr(self, "file", None)
        if file is not None and file.id.valid:
            with contextlib.suppress(OSError, RuntimeError):  # the writes before failed: nothing more to save
                file.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _layout(f: h5py.File, table, per_cell: dict, moments) -> None:
    """The partial file's attributes and datasets, every one written in full (later writes change no metadata)."""
    f.attrs.update(
        format=FORMAT,
        format_version=FORMAT_VERSION,
        gonio_version=table.version,
        created=table.created,
        units="1/sr",
        scene=table.scene,
        complete=False,
    )
    if table.plan:
        f.attrs["plan"] = table.plan
    f.attrs["symmetry"] = table.symmetry
    f.attrs["warnings"] = json.dumps(table.warnings)
    f.attrs["surface_error"] = json.dumps(table.surface_error)
    if table.pooling:
        f.attrs["pooling"] = json.dumps(table.pooling)
    if table.target_split:
        f.attrs["target_split"] = json.dumps(table.target_split)
    # Every dataset contiguous and written in full now: later writes change no metadata.
    for name, values in per_cell.items():
        f.create_dataset(name, data=np.zeros_like(values))
    channels = table.channels
    f["channels"] = channels.astype(h5py.string_dtype()) if channels.dtype.kind in "UO" else channels
    for name, part in (("incident", table.incident), ("outgoing", table.outgoing)):
        g = f.create_group(name)
        g.attrs["scheme"] = part.scheme
        named = isinstance(part.resolution[0], str)  # a Klems basis
        g.attrs["resolution"] = part.resolution[0] if named else np.asarray(part.resolution, dtype=np.int64)
        for key, values in part.arrays().items():
            g[key] = values
    for name, values in table.stats.items():
        f.create_dataset(f"stats/{name}", data=np.zeros_like(values))
    if moments is not None:
        n_in = table.incident.n
        f.create_dataset("accumulated/sums", data=np.zeros((2, n_in, moments.vector().size)))
        f.create_dataset("accumulated/folded", data=np.zeros(n_in, np.int64))


def room(path: Path, nbytes: int, kept: str) -> None:
    """Refuse to begin a file of about ``nbytes`` where the file system or the process limit has no room for it."""
    need = int(nbytes * 1.02) + (1 << 13)  # and HDF5's metadata
    free = shutil.disk_usage(path.parent).free
    limit = resource.getrlimit(resource.RLIMIT_FSIZE)[0]
    if need > free:
        raise StorageError(
            f"cannot write {str(path)!r}: it needs up to {_mib(need)}, {_mib(free)} are free there; {kept}"
        )
    if limit != resource.RLIM_INFINITY and need > limit:
        raise StorageError(
            f"cannot write {str(path)!r}: it needs up to {_mib(need)}, files may hold {_mib(limit)}; {kept}"
        )


def cause(err: OSError) -> str:
    """What an OSError says, without HDF5's record of the call: "No space left on device (errno 28)"."""
    errno = err.errno if err.errno is not None else getattr(err, "args", [None])[0]
    text = str(err)
    for known in ("No space left on device", "File too large", "Disk quota exceeded", "Input/output error"):
        if known in text:
            return f"{known.lower()} (errno {errno})" if isinstance(errno, int) else known.lower()
    return (err.strerror or text.splitlines()[0]).strip()


def _mib(n: int) -> str:
    return f"{n / 2**20:.2f} MiB"


def _put(dataset: h5py.Dataset, axes, index, values) -> None:
    """``dataset[...] = values`` at ``index`` along ``axes`` (an int or a tuple), the rest whole.

    Through h5py's low-level API: its indexing costs about 0.2 ms a call,
    which the main thread would pay some 20 times per cell while the
    workers wait for the interpreter.
    """
    axes, index = (axes, index) if isinstance(axes, tuple) else ((axes,), (index,))
    at = dict(zip(axes, index, strict=True))
    start = tuple(at.get(k, 0) for k in range(dataset.ndim))
    count = tuple(1 if k in at else n for k, n in enumerate(dataset.shape))
    space = dataset.id.get_space()
    space.select_hyperslab(start, count)
    data = np.ascontiguousarray(np.asarray(values, dataset.dtype).reshape(count))
    dataset.id.write(h5py.h5s.create_simple(count), space, data)


def _per_cell(table) -> dict[str, np.ndarray]:
    """The table's arrays indexed by incident cell, under their HDF5 names (the batches: second axis)."""
    out = {"brdf": table.brdf, "stderr": table.stderr}
    optional = {
        "stderr_surface": table.stderr_surface,
        "btdf": table.btdf,
        "btdf_stderr": table.btdf_stderr,
        "btdf_stderr_surface": table.btdf_stderr_surface,
        "surface_batches/brdf": table.batches,
        "surface_batches/rays": table.batch_rays,
        "surface_batches/by_order": table.by_order_batches,
    }
    out |= {name: values for name, values in optional.items() if values is not None}
    out |= {f"energy/{term}": values for term, values in table.energy.items()}
    out |= {f"energy_stderr_surface/{term}": values for term, values in table.energy_stderr_surface.items()}
    out |= {f"by_order/{name}": values for name, values in table.by_order.items()}
    out |= {f"unpooled/{name}": values for name, values in table.unpooled.items()}
    if table.images is not None:
        out["pooling/images"] = table.images
    return out
