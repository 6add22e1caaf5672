"""Tables of other tools as BRDFTables: WINDOW/Radiance Klems XML, and MERL files averaged over cells.

Their values come without error bars (nan), every cell done, the energy
books holding what is reflected alone: tables to set gonio's against
(``gonio compare --table``) or to draw.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .binning import Partition, Uniform
from .klems_xml import read_klems_xml
from .merl import MERL
from .projection import project
from .table import ENERGY_TERMS, STATS, BRDFTable


def from_klems_xml(path: Path | str, side: str | None = None) -> BRDFTable:
    """The reflection of a WINDOW/Radiance BSDF XML file on a Klems basis (genBSDF's, WINDOW's, gonio's).

    ``side``: "interior" (seen from +z, Radiance's front, WINDOW's
    ``Reflection Back``) or "exterior"; by default the interior where the
    file has it. Luminous values, no error bars (nan), on the file's Klems
    cells both sides (:func:`gonio.klems_xml.read_klems_xml`).
    """
    basis, f, notes = read_klems_xml(path, side)
    return _foreign(f[..., None], np.array(["1"]), basis, basis, "none", notes)


def from_merl(
    path: Path | str, incident: Partition | None = None, outgoing: Partition | None = None, symmetry=None
) -> BRDFTable:
    """A MERL file's BRDF averaged over cells: R, G, B, no error bars (nan).

    By default rings of incidence 5 deg wide and a 5 x 5 deg receiver in
    azimuth from the incidence (``symmetry = "isotropic"``); or the cells
    of a table to set it against (``symmetry = "none"`` for full cells).
    Each cell average is the mean of MERL's samples at the
    :func:`gonio.projection.project` nodes (a grid as fine as a 48 x 48
    Shirley-Chiu partition's, finer than MERL's own samples off the peak).
    """
    merl = MERL.read(path)
    symmetry = ("isotropic" if incident is None else "none") if symmetry is None else symmetry
    incident = Uniform(18, 1) if incident is None else incident
    outgoing = Uniform(18, 72) if outgoing is None else outgoing
    relative = symmetry == "isotropic"
    brdf = np.stack(
        [
            project(lambda wi, wo, c=c: merl.eval(wi, wo)[..., c], incident, outgoing, relative=relative)
            for c in range(3)
        ],
        -1,
    )
    notes = [f"read from {path} (MERL, averaged over cells)"]
    return _foreign(brdf, np.array(["R", "G", "B"]), incident, outgoing, symmetry, notes)


def _foreign(brdf, channels, incident, outgoing, symmetry, notes) -> BRDFTable:
    """A table of values from another tool: no error bars (nan), every cell done, energy as reflected alone."""
    n_in, C = incident.n, len(channels)
    albedo = np.einsum("ijc,j->ic", brdf, outgoing.projected_solid_angle)  # foreign tables: fixed cells
    energy = {term: np.zeros((n_in, C)) for term in ENERGY_TERMS}
    energy["reflected"], energy["absorbed"] = albedo, 1.0 - albedo  # absorbed: what is not reflected
    energy["by_bounce"] = albedo[:, None, :]
    stats = {name: np.zeros(n_in) for name in STATS} | {"done": np.ones(n_in, bool)}
    return BRDFTable(
        brdf=brdf,
        stderr=np.full_like(brdf, np.nan),
        channels=channels,
        incident=incident,
        outgoing=outgoing,
        energy=energy,
        stats=stats,
        symmetry=symmetry,
        warnings=[*notes, "no error bars: a table from another tool"],
    )
