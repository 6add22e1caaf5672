"""Coordinates on a cell in which a smooth function of direction stays smooth, for quadrature rules.

A partition maps the unit square onto each cell with equal projected solid
angle per unit area (:meth:`gonio.binning.Partition.at`). That map is not
smooth everywhere: the lift to the hemisphere is a square root at the
horizon (and the equal-angle map at the pole), where
:meth:`~gonio.binning.Partition.singular_edges` says so, and the concentric
map of Shirley and Chiu (1997) switches wedges on the square's diagonals,
which fold the cells they cross (:meth:`~gonio.binning.Partition.folds`).
A Gauss rule on such a cell converges no faster than the midpoint rule,
and its error estimate means nothing. :func:`smooth_coordinates` takes a
rule's nodes in box coordinates ``(s, t)`` to cell coordinates ``(u, v)``
in which the integrand is smooth again, with the Jacobian to weight them:
stretched toward singular edges, and folded cells laid out as their
triangles (Duffy 1982).
"""

from __future__ import annotations

import numba


@numba.njit(nogil=True, cache=True)
def _stretched(s, e):
    """A coordinate ``s`` stretched toward a singular end ``e`` (-1 none, 0, 1, 2 both), and its derivative."""
    if e == 0:
        return s * s, 2 * s
    if e == 1:
        return 1 - (1 - s) * (1 - s), 2 * (1 - s)
    if e == 2:
        return s * s * (3 - 2 * s), 6 * s * (1 - s)
    return s, 1.0


_QUADRANT_TRIANGLES = (  # a cell folded twice, per quadrant: its far edge's corner C and C' - C
    (0.0, 0.0, 1.0, 0.0),
    (1.0, 0.0, 0.0, 1.0),
    (0.0, 1.0, 0.0, -1.0),
    (1.0, 1.0, -1.0, 0.0),
)


@numba.njit(nogil=True, cache=True)
def smooth_coordinates(corner, size, nodes, edges, folds, uv, jacobian):
    """Cell coordinates ``uv (b, q, 2)`` of box nodes, and the Jacobian ``(b, q)``.

    A smooth cell's coordinates are stretched toward its singular edges. A
    cell the map folds (:meth:`~gonio.binning.Partition.folds`) is laid out
    as its triangles, the kinks on the lines ``t = 1/2`` (and ``s = 1/2``
    for four): a triangle with apex V (the kink's end at the pole) and far
    edge from C to C' is ``V + r ((C - V) + w (C' - C))`` (the Duffy map,
    smooth at a pole in V), r stretched toward a far edge on the horizon.
    """
    for b in range(len(corner)):
        pieces, vu, vv, far = folds[b, 0], folds[b, 1], folds[b, 2], folds[b, 3]
        for q in range(len(nodes)):
            s = corner[b, 0] + nodes[q, 0] * size[b]
            t = corner[b, 1] + nodes[q, 1] * size[b]
            if pieces == 1:
                u, du = _stretched(s, edges[b, 0])
                v, dv = _stretched(t, edges[b, 1])
                uv[b, q, 0], uv[b, q, 1] = min(max(u, 0.0), 1.0), min(max(v, 0.0), 1.0)
                jacobian[b, q] = du * dv
                continue
            if pieces == 2:  # apex V, far corner W = 1 - V; the triangles (V, C, W) for t < 1/2, (V, W, C') beyond
                wu, wv = 1 - vu, 1 - vv
                r = s
                if t < 0.5:
                    w, cu, cv, du_, dv_ = 2 * t, wu, vv, 0.0, wv - vv  # C = (wu, vv), C' = W
                else:
                    w, cu, cv, du_, dv_ = 2 * t - 1, wu, wv, vu - wu, 0.0  # C = W, C' = (vu, wv)
                scale = 2.0
            else:  # four triangles about the centre, one per quadrant, far edges the cell's sides
                k = (1 if s >= 0.5 else 0) + (2 if t >= 0.5 else 0)
                r, w = 2 * s - (k % 2), 2 * t - (k // 2)
                cu, cv, du_, dv_ = _QUADRANT_TRIANGLES[k]
                scale = 4.0
            r, dr = _stretched(r, 1 if far == 1 else -1)
            eu, ev = cu - vu, cv - vv
            u = vu + r * (eu + w * du_)
            v = vv + r * (ev + w * dv_)
            uv[b, q, 0], uv[b, q, 1] = min(max(u, 0.0), 1.0), min(max(v, 0.0), 1.0)
            jacobian[b, q] = scale * dr * r * abs(eu * dv_ - ev * du_)
