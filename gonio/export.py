"""Export of BRDF tables to the formats renderers and lighting tools read: ``gonio export``.

One module per format; here the choice of format and the checks every
format shares (a complete table; an output that may be written, and the
writing under a temporary name: :mod:`gonio.files`), so that a failed
export leaves nothing under the name asked for.

- ``klems``: WINDOW/Radiance BSDF XML on a Klems basis (:mod:`gonio.klems_xml`);
- ``merl``: the MERL binary format of isotropic BRDFs (:mod:`gonio.merl`);
- ``rgl``: the RGL material format, Mitsuba 3's ``measured`` (:mod:`gonio.rgl`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .errors import GonioError
from .files import writable, write_atomically
from .klems_xml import check_side, klems_xml
from .merl import merl_bytes
from .rgl import rgl_bytes

FORMATS = {"klems": klems_xml, "merl": merl_bytes, "rgl": rgl_bytes}  # writer: table, name -> (text or bytes, notes)


@dataclass(frozen=True)
class Exported:
    """What :func:`export` wrote: the file, its format, and notes on what was done to the table."""

    path: Path
    format: str
    notes: tuple[str, ...]


def export(
    table, path: Path | str, format: str, overwrite: bool = False, inputs=(), side: str | None = None
) -> Exported:
    """Write ``table`` to ``path`` in ``format`` (one of :data:`FORMATS`); ``path`` must not be one of ``inputs``.

    ``side`` (klems only): "interior", the surface seen from +z (the default),
    or "exterior" (:mod:`gonio.klems_xml`).
    """
    if format not in FORMATS:
        raise GonioError(f"export format {format!r}: must be one of {', '.join(map(repr, FORMATS))}")
    options = {}
    if side is not None:
        if format != "klems":
            raise GonioError(f"side = {side!r} applies to the klems format (Radiance's two sides), not {format!r}")
        options["side"] = check_side(side)
    if not table.complete:
        raise GonioError("the table is incomplete (an interrupted run): resume it before exporting")
    path = Path(path)
    writable(path, overwrite, inputs)
    payload, notes = FORMATS[format](table, name=path.stem, **options)
    write_atomically(path, payload.encode("utf-8") if isinstance(payload, str) else payload, overwrite)
    return Exported(path, format, tuple(notes))
