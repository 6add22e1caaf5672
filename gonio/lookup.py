"""A table's value at a pair of directions: the cells that hold them, interpolated, or reconstructed.

What :meth:`gonio.table.BRDFTable.eval` and ``stderr_at`` return. On cell
layouts, the incident and outgoing cells that hold the directions
(``"nearest"``), or :mod:`gonio.interpolation` between them; on the rgl
layout, the RGL readers' reconstruction (:mod:`gonio.pointvalue`), between
incident nodes too (``"linear"``) or from the nearest alone
(``"linear-outgoing"``). An isotropic table's directions are first turned
to its incidence's azimuth 0. Directions below the horizon give 0;
zero-length or non-finite ones, and incident cells not simulated, nan.
"""

from __future__ import annotations

import numpy as np

from .interpolation import linear
from .pointvalue import incident_slices, reconstruct, reconstruct_error
from .vec import rotate_z, spherical


def _turned(table, wi: np.ndarray, wo: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """An isotropic table's directions turned to its incidence's azimuth 0:
    f((theta_i, phi_i), (theta_o, phi_o)) = f((theta_i, 0), (theta_o, phi_o - phi_i)); others as they are."""
    if table.symmetry != "isotropic":
        return wi, wo
    phi_i = np.arctan2(wi[..., 1], wi[..., 0])
    return rotate_z(wi, -phi_i), rotate_z(wo, -phi_i)


def cells_at(table, wi: np.ndarray, wo: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The incident cell nearest ``wi``, and its outgoing cell that holds ``wo``. ``(..., 3) -> 2 x (...) int``"""
    wi, wo = _turned(table, *np.broadcast_arrays(np.asarray(wi, dtype=float), np.asarray(wo, dtype=float)))
    i = np.asarray(table.incident.cell_of(wi))
    j = np.zeros_like(i)
    for k in np.unique(i):
        at = i == k
        j[at] = table.outgoing_cells(int(k)).cell_of(wo[at])
    return i, j


def lookup(table, values: np.ndarray, wi, wo, interpolation: str = "nearest", error: bool = False) -> np.ndarray:
    """``values (n_in, n_out, C)`` of ``table``'s cells at directions ``wi, wo (..., 3)`` (:meth:`BRDFTable.eval`).

    ``error``: the values are standard errors, carried as such through a reconstruction.
    """
    wi, wo = np.broadcast_arrays(np.asarray(wi, dtype=float), np.asarray(wo, dtype=float))
    valid = np.all(np.isfinite(wi) & np.isfinite(wo), axis=-1)
    valid &= np.any(wi != 0, axis=-1) & np.any(wo != 0, axis=-1)
    up = np.array([0.0, 0.0, 1.0])
    wi, wo = _turned(table, wi, wo)
    wi, wo = np.where(valid[..., None], wi, up), np.where(valid[..., None], wo, up)
    if table.lobe_layout:
        return _lookup_lobes(table, values, wi, wo, valid, interpolation, error)
    i = table.incident.cell_of(wi)
    j = table.outgoing.cell_of(wo)
    above = (wi[..., 2] >= 0) & (wo[..., 2] >= 0)
    valid &= table.stats["done"][i] | ~above
    if interpolation != "nearest":
        use = valid & above
        done = np.where(table.stats["done"][:, None, None], values, np.nan)  # cells not simulated: nan
        inside = np.zeros(wi.shape[:-1] + values.shape[-1:])
        inside[use] = linear(done, table.incident, table.outgoing, wi[use], wo[use], interpolation == "linear")
        return np.where(valid[..., None], inside, np.nan)
    return np.where(valid[..., None], np.where(above[..., None], values[i, j], 0.0), np.nan)


def _lookup_lobes(table, values, wi, wo, valid, interpolation: str, error: bool) -> np.ndarray:
    """:func:`lookup` on the rgl layout: ``wi, wo (..., 3)`` in the table's frame, ``valid (...)``."""
    shape = wi.shape[:-1]
    wi = wi.reshape(-1, 3) / np.linalg.norm(wi.reshape(-1, 3), axis=-1, keepdims=True)
    wo = wo.reshape(-1, 3) / np.linalg.norm(wo.reshape(-1, 3), axis=-1, keepdims=True)
    valid = valid.reshape(-1).copy()
    rec, done = table.outgoing, table.stats["done"]
    if interpolation == "nearest":
        i, j = cells_at(table, wi, wo)
        out = np.where((wi[:, 2:] >= 0) & (wo[:, 2:] >= 0), values[i, j], 0.0)
        valid &= done[i]
    else:
        nodes = None
        if interpolation == "linear-outgoing":  # the nearest node's own reconstruction, at its elevation
            nodes = np.asarray(table.incident.cell_of(wi))
            theta = table.incident.theta_center[nodes]
            phi = np.arctan2(wi[:, 1], wi[:, 0]) if rec.fold else table.incident.phi_center[nodes]
            wi = spherical(theta, phi)
        cells, weights = incident_slices(rec, wi, nodes)
        valid &= np.all(done[cells] | (weights == 0), axis=1)
        filled = np.where(done[:, None, None], values, 0.0)
        out = (reconstruct_error if error else reconstruct)(rec, filled, wi, wo, nodes)
    return np.where(valid[:, None], out, np.nan).reshape(*shape, values.shape[-1])
