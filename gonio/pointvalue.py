"""The point value of a table on the rgl layout, as the RGL format's readers find it (Mitsuba 3, pbrt-v4).

f cos(theta_o) at a pair of directions is ``V(s) D(m) / (4 sigma(wi))``:
``s`` the sample of the half vector m (the incident node's warp inverted,
:mod:`gonio.warp`), ``V`` bilinear between the sample nodes, ``D`` and
``sigma`` the layout's distribution and its projected area, bilinear on
their grids (:mod:`gonio.rgl_space`). Between incident nodes every table is
interpolated linearly in (phi_i, theta_i), as Mitsuba does (Mitsuba's
``measured.cpp``, ``eval``). Each node holds ``V`` from its cell's average
(:func:`node_values`): D carries the fast variation of the lobe exactly,
and V, for a microfacet material its smooth masking and Fresnel factor, is
what is interpolated. ``BRDFTable.eval`` on the rgl layout is
:func:`reconstruct`, its error :func:`reconstruct_error`, and the file
holds :func:`node_values` (:mod:`gonio.rgl`).
"""

from __future__ import annotations

import numpy as np

from .rgl_space import elevation, half_vectors, incidence_coordinates
from .warp import bilinear, parameter_weights


def node_values(receiver, values: np.ndarray, variance: bool = False) -> np.ndarray:
    """What the file holds at each sample node, ``V = f cos(theta_o) 4 sigma(wi) / D(m)``. ``(n_in, C, N, N)``

    ``values (n_in, n, C)``: the table's cell averages f_j. V is taken constant over each cell:
    then the cell's energy ``f_j P_j`` is V times the energy that the layout's own lobe
    ``D / (4 sigma)`` puts there (the receiver's ``reference``), and ``V_j = f_j P_j / reference_j``. Only V, the slowly
    varying part of the lobe (its masking and Fresnel factors, for a microfacet material), is
    averaged over the cell, so the curvature of D within a cell biases nothing. Nodes that are one
    direction share one value, from their cells' energies together: the first column of the
    sample square, which is the pole of the half vectors (m = z at every v), and, unfolded, the
    first and last rows (v = 0 and 1, both the azimuth 180 deg). At normal incidence on an
    isotropic table every column is one value: azimuths from the incidence mean nothing there
    (readers may take the incidence's azimuth to be anything; Mitsuba 3.9's depends on memory it
    leaves unset). ``variance``: the values are variances of f_j, and the result is that of V
    (cells independent).
    """
    P = receiver.projected_solid_angle[..., None]
    turning = receiver.fold & (receiver.incident.theta_center == 0)
    energy = receiver.grid.pool(values * P**2 if variance else values * P, turning)
    reference = receiver.grid.pool(receiver.reference, turning)[..., None]
    with np.errstate(invalid="ignore", divide="ignore"):
        V = np.where(reference > 0, energy / (reference**2 if variance else reference), 0.0)
    return receiver.grid.unfold(np.moveaxis(np.nan_to_num(V), -1, 1))


def reconstruct(receiver, values: np.ndarray, wi: np.ndarray, wo: np.ndarray, nodes=None) -> np.ndarray:
    """f_r(wi, wo) from the cells' ``values (n_in, n, C)`` as the RGL format's readers find it. ``(m, C)``

    ``wi, wo (m, 3)``: unit directions in the table's frame; 0 unless both are above the horizon.
    Between incident nodes each table is interpolated in (phi_i, theta_i) as Mitsuba does; given
    ``nodes (m,)``, each pair reads its own node alone.
    """
    return combine(receiver, node_values(receiver, values), wi, wo, nodes)


def reconstruct_error(receiver, errors: np.ndarray, wi: np.ndarray, wo: np.ndarray, nodes=None) -> np.ndarray:
    """The standard error of :func:`reconstruct` from the cells' errors ``(n_in, n, C)``, as independent."""
    return np.sqrt(combine(receiver, node_values(receiver, errors**2, variance=True), wi, wo, nodes, square=True))


def combine(receiver, V: np.ndarray, wi: np.ndarray, wo: np.ndarray, nodes=None, square: bool = False) -> np.ndarray:
    """f_r from node values ``V (n_in, C, N, N)`` (:func:`node_values`); ``square``: of variances. ``(m, C)``"""
    weights, cells, s, scale, up, wo = reading(receiver, wi, wo, nodes)
    out = np.stack([bilinear(V[:, c], s, cells, weights, square) for c in range(V.shape[1])], -1)
    factor = scale / np.where(up, wo[:, 2], 1.0)
    return np.where(up[:, None], out * (factor**2 if square else factor)[:, None], 0.0)


def reading(receiver, wi, wo, nodes=None):
    """Where the readers find each pair: incident slices and weights, samples, ``D / (4 sigma)``, both up.

    ``-> weights (m, K), cells (m, K), s (m, 2), scale (m,), up (m,) bool, wo (m, 3)``
    """
    wi, wo = np.asarray(wi, float).reshape(-1, 3), np.asarray(wo, float).reshape(-1, 3)
    cells, weights = incident_slices(receiver, wi, nodes)
    uv = half_vectors(wi, wo, receiver.fold)
    s, _ = receiver.warp.invert(uv, cells, weights)
    scale = bilinear(receiver.ndf, uv) / (4 * bilinear(receiver.sigma, incidence_coordinates(wi)))
    up = (wi[:, 2] > 0) & (wo[:, 2] > 0)
    return weights, cells, s, scale, up, wo


def incident_slices(receiver, wi: np.ndarray, nodes=None) -> tuple[np.ndarray, np.ndarray]:
    """The incident nodes each ``wi (m, 3)`` reads and their weights, as Mitsuba interpolates in (phi_i, theta_i);
    given ``nodes (m,)``, each its own alone. ``-> cells (m, K) int, weights (m, K)``"""
    if nodes is not None:
        return np.asarray(nodes, np.int64).reshape(-1, 1), np.ones((len(wi), 1))
    inc = receiver.incident
    params = np.stack([np.arctan2(wi[:, 1], wi[:, 0]), elevation(wi)], -1)
    slices, weights = parameter_weights([inc.phi_nodes, inc.theta_nodes], params)
    return inc.file_cells().ravel()[slices], weights
