"""BRDF tables as WINDOW/Radiance BSDF XML on a Klems basis (the LBNL WindowsBSDF layout).

The file holds one ``WavelengthDataBlock`` per matrix of reflection, rows
the outgoing and columns the incident Klems cells
(``IncidentDataStructure = Columns``), in 1/sr. Radiance reads it with its
BSDF library (``bsdf_m.c``), WINDOW and the three- and five-phase methods
as any genBSDF output.

Which side: gonio's surface is seen from +z (its normal). Radiance's
library puts its *front* at +z, where a surface's normal points and, for a
window, where the room is (genBSDF's manual: "the positive Z-axis points
into the room"); WINDOW's naming is the reverse, its ``Front`` being the
exterior. So the surface seen from +z is the block WINDOW calls
``Reflection Back`` (``bsdf_m.c`` loads it as ``rf``, Radiance's front),
and a polygon whose normal faces the viewer shows it: a floor facing up
into a room, genBSDF's reflection of a device below z = 0 seen from the
room. ``side = "exterior"`` writes it as ``Reflection Front`` instead,
which Radiance reads on its -z side (``rb``): the material of a facade
seen from outside the building, a gonio direction (x, y, z) being then
Radiance's (x, y, -z).

Conventions, as Radiance's library reads such a file:

- WINDOW's incident basis lists directions of incidence: incident cell k
  is the outgoing cell k turned 180 deg in azimuth (``fi_getvec`` and
  ``bi_getvec`` of ``bsdf_m.c``). gonio's ``wi`` points toward the light,
  so the column of gonio's incident cell at (theta, phi) is the Klems cell
  at (theta, phi + 180 deg), on either side.
- Radiance's XML holds luminous values (``Visible``, the CIE Y detector)
  and, for colour, CIE X and Z beside them (``CIE-X``, ``CIE-Z``), as
  wrapBSDF writes them. A grey table is written as Y alone; an ``rgb``
  table (the CIE 1931 RGB primaries) as X, Y, Z by the CIE 1931 matrix
  (rows summing to 1, so grey stays grey). Spectral tables are refused for
  now.

References
----------
- LBNL WINDOW BSDF XML schema, ``BSDF-v1.4.xsd`` (windows.lbl.gov).
- Klems, J. H. (1994). A new method for predicting the solar heat gain of
  complex fenestration systems. ASHRAE Transactions 100(1).
"""

from __future__ import annotations

from xml.sax.saxutils import escape

import numpy as np

from .binning import Klems
from .errors import GonioError

CIE_XYZ_OF_RGB = np.array(  # CIE 1931: X, Y, Z of the RGB primaries (700, 546.1, 435.8 nm), rows summing to 1
    [[0.49000, 0.31000, 0.20000], [0.17697, 0.81240, 0.01063], [0.00000, 0.01000, 0.99000]]
)
DETECTORS = {"CIE-X": "ASTM E308 1931 X.dsp", "Visible": "ASTM E308 1931 Y.dsp", "CIE-Z": "ASTM E308 1931 Z.dsp"}
SIDES = {  # the side the surface is seen from -> WINDOW's name of its reflection block
    "interior": "Reflection Back",  # +z: Radiance's front (bsdf.h), the room of genBSDF's manual
    "exterior": "Reflection Front",  # -z: WINDOW's front, a facade seen from outside
}


def check_side(side: str) -> str:
    """``side`` if it is one of :data:`SIDES`, else a GonioError naming them."""
    if side not in SIDES:
        raise GonioError(f"side = {side!r}: must be one of {', '.join(map(repr, SIDES))}")
    return side


def window_columns(incident: Klems) -> np.ndarray:
    """Per gonio incident cell, its column in WINDOW's incident basis: the cell 180 deg round. ``(n,) int``"""
    turned = incident.centers * np.array([-1.0, -1.0, 1.0])
    return incident.cell_of(turned)


def tristimulus(table) -> tuple[dict[str, np.ndarray], str]:
    """The table's ``(n_in, n_out)`` values per XML block (``Visible``, and ``CIE-X``, ``CIE-Z`` for colour)."""
    labels = [str(c) for c in table.channels]
    if labels == ["1"]:
        return {"Visible": table.brdf[..., 0]}, "the table's one channel, as Y"
    if labels == ["R", "G", "B"]:
        xyz = table.brdf @ CIE_XYZ_OF_RGB.T
        blocks = {"CIE-X": xyz[..., 0], "Visible": xyz[..., 1], "CIE-Z": xyz[..., 2]}
        return blocks, "CIE X, Y, Z of the table's CIE 1931 RGB channels"
    raise GonioError(
        f"klems export takes a grey or rgb table; this one has spectral channels {', '.join(labels)} nm "
        "(simulate with effects.channels = 'rgb', or one channel)"
    )


def klems_xml(table, name: str = "gonio", side: str = "interior") -> tuple[str, list[str]]:
    """The XML text of ``table`` (Klems cells on both sides), and a note on what its values are.

    ``side``: "interior" (the surface seen from +z, Radiance's front) or
    "exterior" (from -z, WINDOW's front; module docstring).
    """
    direction = SIDES[check_side(side)]
    incident, outgoing = table.incident, table.outgoing
    if not (isinstance(incident, Klems) and isinstance(outgoing, Klems)):
        raise GonioError(
            f"klems export needs a table on Klems cells on both sides; this one is {incident.scheme} x "
            f"{outgoing.scheme} (simulate with [incident] and [receiver] scheme = 'klems')"
        )
    if incident.basis != outgoing.basis:
        raise GonioError(
            f"klems export needs one basis on both sides; this table has {incident.name} x {outgoing.name}"
        )
    channels, what = tristimulus(table)
    basis = incident.name
    columns = window_columns(incident)
    data = "\n".join(_wavelength_data(name, values, columns, basis, direction) for name, values in channels.items())
    blocks = "\n".join(
        f"\t\t\t<AngleBasisBlock><Theta>{np.degrees(t):g}</Theta><nPhis>{n}</nPhis>"
        f"<ThetaBounds><LowerTheta>{np.degrees(lo):g}</LowerTheta><UpperTheta>{np.degrees(hi):g}</UpperTheta>"
        "</ThetaBounds></AngleBasisBlock>"
        for t, n, lo, hi in incident.rings()
    )
    text = f"""<?xml version="1.0" encoding="UTF-8"?>
<WindowElement xmlns="http://windows.lbl.gov" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:schemaLocation="http://windows.lbl.gov/BSDF-v1.4.xsd">
<!-- written by gonio {escape(table.version)} from a simulated BRDF table; values: {escape(what)}, 1/sr -->
<WindowElementType>System</WindowElementType>
<FileType>BSDF</FileType>
<Optical>
<Layer>
\t<Material>
\t\t<Name>{escape(name)}</Name>
\t\t<Manufacturer>gonio</Manufacturer>
\t\t<Thickness unit="meter">0</Thickness>
\t\t<DeviceType>Other</DeviceType>
\t</Material>
\t<DataDefinition>
\t\t<IncidentDataStructure>Columns</IncidentDataStructure>
\t\t<AngleBasis>
\t\t\t<AngleBasisName>{basis}</AngleBasisName>
{blocks}
\t\t</AngleBasis>
\t</DataDefinition>
{data}
</Layer>
</Optical>
</WindowElement>
"""
    seen = "from +z (Radiance's front)" if side == "interior" else "from -z (WINDOW's front, Radiance's back)"
    return text, [f"values: {what}, on {basis}", f"'{direction}': the surface seen {seen}"]


def _wavelength_data(name: str, values: np.ndarray, columns: np.ndarray, basis: str, direction: str) -> str:
    """One ``WavelengthData`` element: the reflection ``direction`` of one tristimulus value, ``values [in, out]``."""
    matrix = np.zeros((values.shape[1], values.shape[0]))  # rows outgoing, columns incident
    matrix[:, columns] = values.T
    rows = "\n".join(" ".join(f"{v:.7g}" for v in row) for row in matrix)
    return f"""\t<WavelengthData>
\t\t<LayerNumber>System</LayerNumber>
\t\t<Wavelength unit="Integral">{name}</Wavelength>
\t\t<SourceSpectrum>CIE Illuminant D65 1nm.ssp</SourceSpectrum>
\t\t<DetectorSpectrum>{DETECTORS[name]}</DetectorSpectrum>
\t\t<WavelengthDataBlock>
\t\t\t<WavelengthDataDirection>{direction}</WavelengthDataDirection>
\t\t\t<ColumnAngleBasis>{basis}</ColumnAngleBasis>
\t\t\t<RowAngleBasis>{basis}</RowAngleBasis>
\t\t\t<ScatteringDataType>BRDF</ScatteringDataType>
\t\t\t<ScatteringData>
{rows}
\t\t\t</ScatteringData>
\t\t</WavelengthDataBlock>
\t</WavelengthData>"""


BASIS_KEYS = {"LBNL/Klems Full": "full", "LBNL/Klems Half": "half", "LBNL/Klems Quarter": "quarter"}


def read_klems_xml(path, side: str | None = None) -> tuple[Klems, np.ndarray, list[str]]:
    """The reflection of a WINDOW/Radiance BSDF XML file (genBSDF's, gonio's, WINDOW's) seen from one side.

    ``side``: "interior" (from +z, the block ``Reflection Back``) or
    "exterior" (from -z, ``Reflection Front``), as :func:`klems_xml` writes
    them (module docstring); by default the interior where the file has it,
    else the exterior (the side the notes name). ``-> basis, f (n, n) in
    1/sr indexed [incident, outgoing] as a gonio table, notes``. The
    luminous block is read (``Visible``, detector CIE Y or none). Anything
    else is refused with one line: not XML, no Klems basis, a tensor tree,
    no reflection of the side asked, too few or too many values.
    """
    import xml.etree.ElementTree as ET

    if side is not None:
        check_side(side)
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as err:
        raise GonioError(f"{str(path)!r} is not a BSDF XML file: {err}") from None
    except OSError as err:
        raise GonioError(f"cannot read {str(path)!r}: {err.strerror or err}") from None

    def text(node, tag: str) -> str:
        found = node.find(f".//{{*}}{tag}")
        if found is None:
            found = node.find(f".//{tag}")
        return "" if found is None or found.text is None else found.text.strip()

    structure = text(root, "IncidentDataStructure")
    if structure not in ("Columns", "Rows"):
        raise GonioError(
            f"{str(path)!r}: IncidentDataStructure {structure or 'missing'!r}; gonio reads Klems matrices "
            "(Columns or Rows), not tensor trees"
        )
    name = text(root, "AngleBasisName")
    if name not in BASIS_KEYS:
        raise GonioError(f"{str(path)!r}: angle basis {name or 'missing'!r}; gonio reads {', '.join(BASIS_KEYS)}")
    basis = Klems(BASIS_KEYS[name])
    blocks = {}  # WavelengthDataDirection -> the luminous block
    for data in root.iter():
        if not data.tag.endswith("WavelengthData"):
            continue
        if text(data, "Wavelength") != "Visible" or "1931 X" in text(data, "DetectorSpectrum"):
            continue
        if "1931 Z" in text(data, "DetectorSpectrum"):
            continue
        for block in data:
            if block.tag.endswith("WavelengthDataBlock"):
                blocks[text(block, "WavelengthDataDirection")] = block
    if side is None:
        side = "interior" if SIDES["interior"] in blocks else "exterior"
    chosen = blocks.get(SIDES[side])
    if chosen is None:
        other = [name for name, d in SIDES.items() if d in blocks]
        has = f"; it has {SIDES[other[0]]!r}, the {other[0]} side" if other else ""
        raise GonioError(f"{str(path)!r} has no luminous (Visible) {SIDES[side]!r} block (the {side} side){has}")
    for axis in ("ColumnAngleBasis", "RowAngleBasis"):
        if text(chosen, axis) != name:
            raise GonioError(f"{str(path)!r}: {axis} {text(chosen, axis)!r}; gonio reads {name} on both axes")
    try:
        values = np.array(text(chosen, "ScatteringData").replace(",", " ").split(), float)
    except ValueError:
        raise GonioError(f"{str(path)!r}: ScatteringData holds something other than numbers") from None
    n = basis.n
    if values.size != n * n:
        raise GonioError(f"{str(path)!r}: ScatteringData holds {values.size} values; {name} needs {n} x {n} = {n * n}")
    matrix = values.reshape(n, n) if structure == "Columns" else values.reshape(n, n).T  # [outgoing, column]
    seen = "+z" if side == "interior" else "-z"
    note = f"read from {path} ({name}, {SIDES[side]}: the surface seen from {seen}, luminous)"
    return basis, matrix[:, window_columns(basis)].T, [note]
