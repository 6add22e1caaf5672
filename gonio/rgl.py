"""BRDF tables in the RGL material format of Dupuy and Jakob (2018): ``.bsdf``, read by Mitsuba 3 and pbrt-v4.

The format stores, per incident direction (nodes in theta_i, and phi_i for an
anisotropic material), the BRDF on a grid of a *sample space* that a warp
maps onto half vectors: the warp is the visible normal distribution (VNDF)
of a microfacet distribution D, so that the grid is fine where the lobe is.
The container is a Mitsuba tensor file (little endian): ``"tensor_file\\0"``,
version 1.0, the field count, then per field its name, rank, dtype code,
offset and shape, and the C-ordered data.

Fields, as Mitsuba 3's ``measured`` plugin reads them (``measured.cpp``):

- ``theta_i``, ``phi_i``: the incident nodes (radians): 17 azimuths over
  [-pi, pi], no symmetry assumed, for isotropic tables too (Mitsuba 3.9 leaves
  the symmetry reduction of a file with one azimuth unset, ``m_reduction``,
  and its eval at normal incidence then changes from run to run);
- ``ndf``, ``sigma``: D on the grid ``theta_m = (pi/2) u^2``,
  ``phi_m = (2 v - 1) pi``, and its projected area
  ``sigma(w) = int D(m) max(0, m.w) dm``;
- ``vndf``: per incident node, ``D(m) max(0, wi.m) / sigma(wi)`` on that grid
  with the Jacobian ``2 pi^2 u sin(theta_m)`` of the (u, v) map;
- ``rgb`` (or ``spectra`` with ``wavelengths``): per incident node, f cos(theta_o)
  at the sample grid's nodes carried through the warp; ``jacobian = 0``:
  the values are used as they are (eval does not divide by D);
- ``luminance``: the density sampling follows, Y of those values times
  ``d(omega_o) / d(sample)``.

gonio's D is the table's own: the Beckmann distribution with the slope
covariance of the lobe nearest normal incidence (:func:`gonio.compare.lobe_moments`,
Heitz 2014 §2.3), mixed with 5% of a uniform one so that the grid reaches
every direction (multiple scattering, grazing angles). The values are the
table's :meth:`~gonio.table.BRDFTable.eval` with
``interpolation="linear-outgoing"``: each incident node takes its cell's row,
whose albedo it keeps, interpolated over the outgoing directions; Mitsuba
blends the nodes' slices between them.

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
from .microfacet import Beckmann
from .vec import spherical

THETA_NODES = 25  # incident elevations, uniform in theta from 0 to THETA_MAX
THETA_MAX = np.radians(89.5)
PHI_NODES = 17  # incident azimuths, over [-pi, pi]
GRID = 64  # sample-space and D grids, per side
UNIFORM = 0.05  # share of a uniform distribution in the warp's D
_DTYPES = {np.dtype(np.uint8): 1, np.dtype(np.float32): 10}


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


def _theta(u):
    return np.square(u) * (np.pi / 2)


def _phi(v):
    return (2 * v - 1) * np.pi


def bilinear(table: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``table[rows v, columns u]`` on the nodes ``u = i / (W - 1)``, ``v = j / (H - 1)``, bilinear, clamped."""
    H, W = table.shape
    x, y = np.clip(u, 0, 1) * (W - 1), np.clip(v, 0, 1) * (H - 1)
    i, j = np.minimum(x.astype(int), W - 2), np.minimum(y.astype(int), H - 2)
    fx, fy = x - i, y - j
    return (table[j, i] * (1 - fx) + table[j, i + 1] * fx) * (1 - fy) + (
        table[j + 1, i] * (1 - fx) + table[j + 1, i + 1] * fx
    ) * fy


def _linear_segment(s, n, v0, v1):
    """t in [0, 1] where ``int_0^t lerp(v0, v1) / n = s``: the inverse of a linear density's cumulative."""
    s = s * 2 * n
    varies = np.abs(v0 - v1) > 1e-4 * (v0 + v1)
    denominator = np.where(varies, v0 - v1, v0 + v1)
    t = np.where(varies, v0 - np.sqrt(np.maximum(v0 * v0 + s * (v1 - v0), 0)), s)
    return np.where(denominator != 0, t / np.where(denominator != 0, denominator, 1), t)


def warp(density: np.ndarray, sx: np.ndarray, sy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sample space -> (u, v) through the bilinear ``density[v, u]``: marginal in v, then conditional in u.

    The continuous warp of Mitsuba's ``Marginal2D`` (and of Dupuy and Jakob
    2018): the cumulatives of the bilinear interpolant, inverted exactly.
    """
    d = np.asarray(density, float)
    H, W = d.shape
    conditional = np.cumsum(0.5 / (W - 1) * (d[:, :-1] + d[:, 1:]), axis=1)
    rows = conditional[:, -1]
    marginal = np.cumsum(0.5 / (H - 1) * (rows[:-1] + rows[1:]))
    scale = 1.0 / marginal[-1]
    d, conditional, rows, marginal = d * scale, conditional * scale, rows * scale, marginal * scale
    eps = np.finfo(np.float32).eps / 2
    sx, sy = np.clip(sx, eps, 1 - eps), np.clip(sy, eps, 1 - eps)
    row = np.clip(np.searchsorted(marginal, sy), 0, H - 2)
    sy = sy - np.where(row > 0, marginal[np.maximum(row - 1, 0)], 0)
    r0, r1 = rows[row], rows[row + 1]
    ty = _linear_segment(sy, H - 1, r0, r1)
    sx = sx * (r0 + (r1 - r0) * ty)
    cumulative = conditional[row] * (1 - ty)[:, None] + conditional[row + 1] * ty[:, None]
    column = np.clip((cumulative < sx[:, None]).sum(axis=1), 0, W - 2)
    sx = sx - np.where(column > 0, cumulative[np.arange(len(column)), np.maximum(column - 1, 0)], 0)
    c0 = d[row, column] * (1 - ty) + d[row + 1, column] * ty
    c1 = d[row, column + 1] * (1 - ty) + d[row + 1, column + 1] * ty
    return (column + _linear_segment(sx, W - 1, c0, c1)) / (W - 1), (row + ty) / (H - 1)


class WarpDistribution:
    """The D the sample grid follows: the table's Beckmann lobe, 5% uniform. ``D(m) (..., 3) -> (...)``."""

    def __init__(self, table):
        from .compare import lobe_moments

        alpha_u, alpha_v, rotation = lobe_moments(table)
        floor = 1e-3
        self.beckmann = Beckmann(max(alpha_u, floor), max(alpha_v, floor), rotation)

    def __call__(self, m: np.ndarray) -> np.ndarray:
        return (1 - UNIFORM) * self.beckmann.D(m) + UNIFORM / np.pi * (m[..., 2] > 0)

    def tables(self) -> tuple[np.ndarray, np.ndarray]:
        """``ndf`` and ``sigma`` on the (u, v) grid: ``(H, W)`` each."""
        rows = GRID
        u, v = np.linspace(0, 1, GRID), np.linspace(0, 1, rows)
        directions = spherical(*np.meshgrid(_theta(u), _phi(v)))
        ndf = self(directions)
        n = 4 * GRID  # sigma by the midpoint rule on the same map, its Jacobian 2 pi^2 u sin(theta)
        qu, qv = (np.arange(n) + 0.5) / n, (np.arange(2 * n) + 0.5) / (2 * n)
        QU, QV = np.meshgrid(qu, qv)
        m = spherical(_theta(QU), _phi(QV)).reshape(-1, 3)
        weight = (self(m) * (2 * np.pi**2 * QU * np.sin(_theta(QU))).ravel()) / m.shape[0]
        sigma = (np.maximum(directions.reshape(-1, 3) @ m.T, 0) @ weight).reshape(rows, GRID)
        return ndf.astype(np.float32), sigma.astype(np.float32)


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


def rgl_fields(table, name: str = "gonio") -> tuple[dict, list[str]]:
    """The fields of the ``.bsdf`` file of ``table``, and notes on what was done."""
    kind, mix, wavelengths = channels_of(table)
    theta_i = np.linspace(0.0, THETA_MAX, THETA_NODES).astype(np.float32)
    phi_i = np.linspace(-np.pi, np.pi, PHI_NODES).astype(np.float32)
    D = WarpDistribution(table)
    ndf, sigma = D.tables()
    u, v = np.linspace(0, 1, GRID), np.linspace(0, 1, GRID)
    U, V = np.meshgrid(u, v)  # rows v (phi_m), columns u (theta_m)
    jacobian_u = 2 * np.pi**2 * U * np.sin(_theta(U))
    n_out = mix.shape[0]
    values = np.zeros((len(phi_i), len(theta_i), n_out, GRID, GRID), np.float32)
    vndf = np.zeros((len(phi_i), len(theta_i), GRID, GRID), np.float32)
    luminance = np.zeros((len(phi_i), len(theta_i), GRID, GRID), np.float32)
    luminous = (CIE_XYZ_OF_RGB[1] if kind == "rgb" else np.full(n_out, 1 / n_out)) @ mix
    for a, phi in enumerate(phi_i):
        for b, theta in enumerate(theta_i):
            wi = spherical(float(theta), float(phi))
            m = spherical(_theta(U), _phi(V))
            s_wi = bilinear(sigma, np.sqrt(float(theta) / (np.pi / 2)), (float(phi) + np.pi) / (2 * np.pi))
            vndf[a, b] = jacobian_u * D(m) * np.maximum(m @ wi, 0) / s_wi
            ux, uy = warp(vndf[a, b], U.ravel(), V.ravel())
            m = spherical(_theta(ux), _phi(uy))
            cos_h = m @ wi
            wo = 2 * cos_h[:, None] * m - wi
            f = table.eval(np.broadcast_to(wi, wo.shape), wo, "linear-outgoing")
            f = np.where(np.isfinite(f), f, 0.0) * np.maximum(wo[:, 2], 0)[:, None]
            values[a, b] = (f @ mix.T).T.reshape(n_out, GRID, GRID)
            density = bilinear(vndf[a, b], ux, uy) / np.mean(_trapezoid_cells(vndf[a, b]))
            to_omega = 2 * np.pi**2 * ux * np.sin(_theta(ux)) * 4 * np.maximum(cos_h, 0) / np.maximum(density, 1e-30)
            luminance[a, b] = np.maximum(f @ luminous * to_omega, 0).reshape(GRID, GRID)
    fields = {
        "description": f"{name}: a BRDF table simulated by gonio {table.version}",
        "jacobian": np.zeros(1, np.uint8),
        "theta_i": theta_i,
        "phi_i": phi_i,
        "ndf": ndf,
        "sigma": sigma,
        "vndf": vndf,
        "luminance": luminance + 1e-12 * luminance.max(),  # no slice without density
        kind: values,
    }
    if wavelengths is not None:
        fields["wavelengths"] = wavelengths
    notes = [
        f"{len(theta_i)} x {len(phi_i)} incident nodes, "
        f"{GRID} x {GRID} samples; D: Beckmann {D.beckmann.alpha_x:.3f} x {D.beckmann.alpha_y:.3f} of the lobe",
    ]
    return fields, notes


def rgl_bytes(table, name: str = "gonio") -> tuple[bytes, list[str]]:
    """The ``.bsdf`` file of ``table``, and notes."""
    fields, notes = rgl_fields(table, name)
    return tensor_file(fields), notes


def _trapezoid_cells(d: np.ndarray) -> np.ndarray:
    """The mean of the bilinear interpolant on each cell of ``d``'s grid (its integral over the unit square)."""
    return 0.25 * (d[:-1, :-1] + d[1:, :-1] + d[:-1, 1:] + d[1:, 1:])
