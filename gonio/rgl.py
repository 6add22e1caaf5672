"""BRDF tables in the RGL material format of Dupuy and Jakob (2018): ``.bsdf``, read by Mitsuba 3 and pbrt-v4.

The format stores, per incident node (elevations theta_i, and azimuths
phi_i for an anisotropic material), the BRDF at the nodes of a grid of a
*sample space* that a warp carries onto half vectors, so that the grid is
fine where the lobe is. The container is a Mitsuba tensor file (little
endian): ``"tensor_file\\0"``, version 1.0, the field count, then per field
its name, rank, dtype code, offset and shape, and the C-ordered data.

Fields, as Mitsuba 3's ``measured`` plugin reads them (``measured.cpp``), and
pbrt-v4's ``MeasuredBxDF``:

- ``theta_i``, ``phi_i``: the incident nodes (radians). One azimuth is an
  isotropic file, its half vectors' azimuths taken from the incidence's;
  several span [-pi, pi];
- ``ndf``, ``sigma``: a distribution of normals D on the grid
  ``theta_m = (pi/2) u^2``, ``phi_m = (2 v - 1) pi``, and its projected area
  ``sigma(w) = int D(m) max(0, m.w) dm`` on the same grid of incidences;
- ``vndf``: per incident node, the density of the warp on that grid
  (:mod:`gonio.warp`);
- ``rgb`` (or ``spectra`` with ``wavelengths``): per incident node, the
  values V at the sample nodes, of which the readers make
  ``f cos(theta_o) = V D(m) / (4 sigma(wi))`` (``jacobian = 1``; pbrt-v4
  reads every file so, whatever its flag);
- ``luminance``: the density sampling follows, over the sample space.

A table on the rgl layout (:mod:`gonio.lobe`) is written as it is: its
nodes, warps, D and node values (:func:`gonio.pointvalue.node_values`).
Any other table is read onto that layout first: 25 x 17 incident nodes (one
azimuth for an isotropic table), samples warped by the Beckmann
distribution of the lobe nearest normal incidence
(:func:`gonio.compare.lobe_moments`, Heitz 2014 §2.3), 65 x 65 samples so
that the readers' bilinear steps follow the table's own lookup, and at each sample
node the table's :meth:`~gonio.table.BRDFTable.eval` with
``interpolation="linear-outgoing"`` (each incident node takes its cell's
row, whose albedo it keeps). An isotropic file's values are symmetric about
the plane of incidence (the layout's folded grid), so that Mitsuba 3.9,
which leaves the symmetry reduction of such a file unset
(``m_reduction``), reads the same whatever that holds.

References
----------
- Dupuy, J. and Jakob, W. (2018). An adaptive parameterization for efficient
  material acquisition and rendering. ACM Transactions on Graphics 37(6).
- Heitz, E. (2014). Understanding the masking-shadowing function in
  microfacet-based BRDFs. JCGT 3(2).
"""

from __future__ import annotations

import struct

import numpy as np

from .errors import GonioError
from .klems_xml import CIE_XYZ_OF_RGB
from .lobe import RGLIncident, RGLReceiver
from .microfacet import Beckmann
from .pointvalue import node_values
from .rgl_space import ALPHA_FLOOR, LobeDistribution
from .warp import bilinear

_DTYPES = {np.dtype(np.uint8): 1, np.dtype(np.float32): 10}
RESAMPLED = 65  # sample nodes per side when a table of other cells is read onto the layout: as fine as its lookup


def tensor_file(fields: dict) -> bytes:
    """Mitsuba's tensor file of ``fields`` (name -> uint8 or float32 array, or text)."""
    arrays = {}
    for name, value in fields.items():
        value = np.frombuffer(value.encode(), np.uint8) if isinstance(value, str) else np.ascontiguousarray(value)
        arrays[name] = value.astype(value.dtype.newbyteorder("<"))  # the native dtype on little-endian hosts
    head = b"tensor_file\0" + struct.pack("<BBI", 1, 0, len(arrays))
    position = len(head) + sum(2 + len(k.encode()) + 11 + 8 * v.ndim for k, v in arrays.items())
    offsets = {}
    for name, value in arrays.items():
        position = -(-position // 8) * 8
        offsets[name] = position
        position += value.nbytes
    out = bytearray(head)
    for name, value in arrays.items():
        out += struct.pack("<H", len(name.encode())) + name.encode()
        out += struct.pack("<HBQ", value.ndim, _DTYPES[value.dtype], offsets[name])
        out += struct.pack(f"<{value.ndim}Q", *value.shape)
    for name, value in arrays.items():
        out += b"\0" * (offsets[name] - len(out)) + value.tobytes()
    return bytes(out)


def channels_of(table) -> tuple[str, np.ndarray, np.ndarray | None]:
    """``"rgb"`` or ``"spectra"``, the ``(C_out, C)`` matrix from the table's channels, and the wavelengths."""
    labels = [str(c) for c in table.channels]
    if labels == ["1"]:
        return "rgb", np.ones((3, 1)), None
    if labels == ["R", "G", "B"]:
        return "rgb", np.eye(3), None
    if table.channels.dtype.kind == "f":
        return "spectra", np.eye(len(labels)), np.asarray(table.channels, np.float32)
    raise GonioError(f"rgl export: channels {', '.join(labels)} are neither grey, rgb nor wavelengths")


def resampling_layout(table) -> RGLReceiver:
    """The rgl layout a table of other cells is read onto: the format's nodes, the table's own lobe."""
    from .compare import lobe_moments

    alpha_u, alpha_v, rotation = lobe_moments(table)
    alpha_u, alpha_v = max(alpha_u, ALPHA_FLOOR), max(alpha_v, ALPHA_FLOOR)
    isotropic = table.symmetry == "isotropic"
    if isotropic:
        mean = float(np.sqrt((alpha_u**2 + alpha_v**2) / 2))
        distribution = LobeDistribution(Beckmann(mean, mean))
    else:
        distribution = LobeDistribution(Beckmann(alpha_u, alpha_v, rotation))
    return RGLReceiver(RGLIncident(n_phi=1 if isotropic else 17), distribution, RESAMPLED)


def sampled_values(table, receiver: RGLReceiver) -> np.ndarray:
    """Node values ``V = f cos(theta_o) 4 sigma / D`` of ``table`` read at every sample node. ``(n_in, C, N, N)``"""
    nodes = receiver.grid.nodes()
    V = np.zeros((receiver.incident.n, len(table.channels), receiver.n))
    for i, wi in enumerate(receiver.node_directions):
        uv, wo, _ = receiver.warped(i, nodes)
        f = table.eval(np.broadcast_to(wi, wo.shape), wo, "linear-outgoing")
        cos = np.maximum(wo[:, 2], 0.0)
        V[i] = (np.nan_to_num(f) * (cos * 4 * receiver.node_sigma[i] / bilinear(receiver.ndf, uv))[:, None]).T
    V = receiver.grid.unfold(V)
    if receiver.fold:  # normal incidence on an isotropic table: no azimuth from the incidence (node_values)
        V[receiver.incident.theta_center == 0] = V[receiver.incident.theta_center == 0].mean(axis=-2, keepdims=True)
    return V


def rgl_fields(table, name: str = "gonio") -> tuple[dict, list[str]]:
    """The fields of the ``.bsdf`` file of ``table``, and notes on what was done."""
    kind, mix, wavelengths = channels_of(table)
    if table.lobe_layout:
        receiver = table.outgoing
        V = node_values(receiver, table.brdf)
        how = "written as it is"
    else:
        receiver = resampling_layout(table)
        V = sampled_values(table, receiver)
        how = f"read onto the rgl layout from {table.incident.scheme} x {table.outgoing.scheme} cells"
    incident = receiver.incident
    cells = incident.file_cells()  # (n_phi, n_theta)
    values = np.einsum("oc,icab->ioab", mix, V)
    luminous = (CIE_XYZ_OF_RGB[1] if kind == "rgb" else np.full(mix.shape[0], 1 / mix.shape[0])) @ mix
    per_sample = np.zeros((incident.n, receiver.n))  # d(f cos dwo) / ds per unit V: D / (4 sigma) |dwo / ds|
    for i in range(incident.n):
        uv, _, jacobian = receiver.warped(i, receiver.grid.nodes())
        per_sample[i] = jacobian * bilinear(receiver.ndf, uv) / (4 * receiver.node_sigma[i])
    luminance = np.maximum(np.einsum("c,icab->iab", luminous, V) * receiver.grid.unfold(per_sample), 0.0)
    luminance += 1e-6 * luminance.max(axis=(1, 2), keepdims=True) + 1e-30  # no slice or patch without density
    fields = {
        "description": f"{name}: a BRDF table simulated by gonio {table.version}",
        "jacobian": np.ones(1, np.uint8),
        "theta_i": incident.theta_nodes.astype(np.float32),
        "phi_i": incident.phi_nodes.astype(np.float32),
        "ndf": receiver.ndf.astype(np.float32),
        "sigma": receiver.sigma.astype(np.float32),
        "vndf": receiver.vndf[cells].astype(np.float32),
        "luminance": luminance[cells].astype(np.float32),
        kind: values[cells].astype(np.float32),
    }
    if wavelengths is not None:
        fields["wavelengths"] = wavelengths
    b = receiver.distribution.beckmann
    notes = [
        f"{how}: {len(incident.theta_nodes)} x {len(incident.phi_nodes)} incident nodes, {receiver.N} x "
        f"{receiver.N} samples; D: Beckmann {b.alpha_x:.3f} x {b.alpha_y:.3f}",
    ]
    return fields, notes


def rgl_bytes(table, name: str = "gonio") -> tuple[bytes, list[str]]:
    """The ``.bsdf`` file of ``table``, and notes."""
    fields, notes = rgl_fields(table, name)
    return tensor_file(fields), notes
