"""Embree ray queries on one periodic tile, with wrap-around tracing.

A ray that leaves the tile sideways below its top plane re-enters through the
opposite side (the surface is the periodic tiling of the tile) and is traced
on, inside a bounded loop. A ray that reaches the top plane has escaped. One
that reaches the bottom plane, or hits a facet from behind, got under the
surface through a crack; it is reported as lost and counted as `unresolved`.
On a finite patch (not tiled) a ray that leaves sideways is lost as well.

Hit points are recomputed in float64 on the plane of the facet Embree names,
so that the offset of a secondary origin along the facet normal is measured
from the true facet, not from a float32 estimate. Hits on the facet a ray has
just left (before any wrap) are rejected and the ray is traced on.

Rays are followed through all their crossings in one compiled loop
(:func:`_trace`, numba, GIL released) that sends them to Embree in packets
of ``PACKET`` lanes (gonio.embree): a lane keeps its ray until the ray hits,
escapes or is lost, then takes the next one, so packets stay full and hold
neighbouring rays. No Python runs between two queries, and threads trace
side by side. Each ray meets the same queries, in the same order, as if
traced alone.

Known pitfalls: Embree works in float32 with tnear = 0 (hence normalised tile
coordinates and the offset); rays may report a hit twice on a shared edge
(Embree #188), and robust mode is used so that shared edges are watertight.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from .embree import PACKET, TriangleScene, aim, facet, first_hits, intersect, ray_packet
from .mesh import Tile

MAX_WRAPS = 1024  # bound on tile crossings per trace; beyond it a ray is `unresolved`


@dataclass
class Trace:
    """Where each traced ray ended.

    Index arrays refer to the rays passed to :meth:`Tracer.trace`.

    Attributes
    ----------
    hit : (h,) int         rays that hit a facet from the front
    prim : (h,) int        the facet each of them hit
    point : (h, 3) float   hit point on the facet plane, tile coordinates
    normal : (h, 3) float  unit normal of that facet
    escaped : (e,) int     rays that left through the top plane
    sunk : (s,) int        rays inside the substrate that left through the bottom plane (transmitted)
    lost : (l,) int        rays that got under the surface or hit the wrap bound
    segments : int         ray queries sent to Embree
    self_hits : int        hits on the facet just left, rejected and traced on
    """

    hit: np.ndarray
    prim: np.ndarray
    point: np.ndarray
    normal: np.ndarray
    escaped: np.ndarray
    lost: np.ndarray
    segments: int
    sunk: np.ndarray
    self_hits: int


class Tracer:
    """An Embree scene over one tile; thread-safe after construction."""

    def __init__(self, tile: Tile):
        self.tile = tile
        self.scene = TriangleScene(tile.mesh.vertices, tile.mesh.faces)

    def intersect(self, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """Raw Embree query: facet index of the first hit or -1. ``(n, 3), (n, 3) -> (n,)``"""
        prim = np.empty(len(origins), np.int32)
        first_hits(self.scene.handle, self.scene.half, np.asarray(origins, float), np.asarray(directions, float), prim)
        return prim

    def trace(
        self,
        origins: np.ndarray,
        directions: np.ndarray,
        exclude: np.ndarray | None = None,
        inside: np.ndarray | None = None,
    ) -> Trace:
        """Trace rays through the periodic surface until they hit, escape or are lost.

        Parameters
        ----------
        origins : (n, 3) float
            Ray origins in tile coordinates, inside the tile's slab.
        directions : (n, 3) float
            Unit directions (not modified).
        exclude : (n,) int, optional
            Facet each ray has just left (-1 for none); a hit on it before the
            ray first wraps is rejected.
        inside : (n,) bool, optional
            Rays travelling inside the substrate (refracted into it): they
            meet the surface from below (a back-face hit is their hit, a
            front-face one a crack) and leave through the bottom plane (sunk).
        """
        tile = self.tile
        n = len(origins)
        fate = np.empty(n, np.int8)
        hit, prim = np.empty(n, np.int64), np.empty(n, np.int64)  # int64: prim is the next bounce's exclude, uncopied
        point, normal = np.empty((n, 3)), np.empty((n, 3))
        h, segments, self_hits = _trace(
            self.scene.handle,
            self.scene.half,
            np.asarray(origins, float),
            np.asarray(directions, float),
            np.full(n, -1, np.int64) if exclude is None else np.asarray(exclude, np.int64),
            np.zeros(n, bool) if inside is None else np.asarray(inside, bool),
            tile.planes,
            *tile.period,
            tile.z_top,
            tile.z_bottom,
            tile.epsilon,
            tile.periodic,
            fate,
            hit,
            prim,
            point,
            normal,
        )
        return Trace(
            hit=hit[:h],
            prim=prim[:h],
            point=point[:h],
            normal=normal[:h],
            escaped=np.flatnonzero(fate == ESCAPED),
            lost=np.flatnonzero(fate == LOST),
            segments=segments,
            self_hits=self_hits,
            sunk=np.flatnonzero(fate == SUNK),
        )


HIT, ESCAPED, SUNK, LOST = 0, 1, 2, 3  # a traced ray's fate


@numba.njit(nogil=True, cache=True, error_model="numpy")
def _trace(
    scene, half, o, d, exclude, inside, planes, px, py, z_top, z_bottom, eps, periodic, fate, hit, prim, point, normal
):
    """Each ray's crossings of the tile, ``PACKET`` rays at a time (see :meth:`Tracer.trace`).

    Writes each ray's ``fate`` (n,) int8 and, for the ``h`` rays that hit, in
    ray order: ``hit`` (the ray), ``prim``, ``point`` and ``normal``.
    Returns ``(h, segments, self_hits)``. Divisions by zero give inf or nan as
    in numpy: a ray with d_z = 0 never meets the top or bottom plane, one with
    d_x = 0 never a side in x.

    Two passes. The first follows the rays through Embree, each in a lane of
    the packet, until it meets a facet other than the one it left, escapes
    or is lost (at most MAX_WRAPS queries each); the second looks up the
    facets met, whose planes (16 MB at 512^2, met once or so each) come from
    memory: independent loads, which the CPU overlaps, instead of stalls
    between two Embree calls.
    """
    record, words, valid = ray_packet()
    lane = np.full(PACKET, -1)  # the ray each lane follows, or -1 for a free lane
    crossings = np.zeros(PACKET, np.int64)  # queries its ray has had
    left = np.empty(PACKET, np.int64)  # the facet its ray has just left, or -1
    at = np.empty((len(o), 3))  # the origin of the segment that met a facet
    here = np.empty((PACKET, 3))  # each lane's current origin, float64
    met = np.full(len(o), -1, np.int32)  # the facet a ray ended on, or -1
    fate[:] = LOST  # unless a ray ends otherwise within MAX_WRAPS crossings
    segments = self_hits = 0
    next_ray = busy = 0
    while True:
        for k in range(PACKET):  # a free lane takes the next ray
            if lane[k] < 0 and next_ray < len(o):
                i = next_ray
                lane[k], crossings[k], left[k], next_ray, busy = i, 0, exclude[i], next_ray + 1, busy + 1
                here[k, 0], here[k, 1], here[k, 2] = o[i, 0], o[i, 1], o[i, 2]
        if busy == 0:
            break
        for k in range(PACKET):
            valid[k] = 0
            if lane[k] >= 0:
                i = lane[k]
                aim(record, words, valid, k, here[k, 0], here[k, 1], here[k, 2], d[i, 0], d[i, 1], d[i, 2])
        intersect(scene, record, valid)
        segments += busy
        for k in range(PACKET):
            i = lane[k]
            if i < 0:
                continue
            crossings[k] += 1
            ox, oy, oz = here[k, 0], here[k, 1], here[k, 2]
            dx, dy, dz = d[i, 0], d[i, 1], d[i, 2]
            f = facet(record, words, half, k)
            going = True  # the ray needs another query
            if f >= 0:
                if f != left[k]:  # a hit or a crack: the second pass tells which
                    met[i], at[i, 0], at[i, 1], at[i, 2] = f, ox, oy, oz
                    going = False
                else:  # the facet just left: step off it again (downward if inside) and retry
                    self_hits += 1
                    qx, qy, qz, nx, ny, nz, _ = _on_plane(planes, f, ox, oy, oz, dx, dy, dz)
                    side = -eps if inside[i] else eps
                    here[k, 0], here[k, 1], here[k, 2] = qx + side * nx, qy + side * ny, qz + side * nz
            else:
                end, x, y, z = _leave(ox, oy, oz, dx, dy, dz, inside[i], px, py, z_top, z_bottom, eps, periodic)
                going = end < 0
                if going:
                    here[k, 0], here[k, 1], here[k, 2] = x, y, z
                else:
                    fate[i] = end
                left[k] = -1  # in the next tile the same facet index is another facet
            if not going or crossings[k] == MAX_WRAPS:
                lane[k], busy = -1, busy - 1
    h = 0
    for i in range(len(o)):
        f = met[i]
        if f < 0:
            continue
        qx, qy, qz, nx, ny, nz, cos_in = _on_plane(planes, f, at[i, 0], at[i, 1], at[i, 2], d[i, 0], d[i, 1], d[i, 2])
        if (cos_in < 0) != inside[i]:  # the front face from above, the back face from inside
            fate[i], hit[h], prim[h] = HIT, i, f
            point[h, 0], point[h, 1], point[h, 2] = qx, qy, qz
            normal[h, 0], normal[h, 1], normal[h, 2] = nx, ny, nz
            h += 1
        # else the ray got under the surface through a crack: lost
    return h, segments, self_hits


@numba.njit(nogil=True, cache=True, error_model="numpy")
def _leave(ox, oy, oz, dx, dy, dz, below, px, py, z_top, z_bottom, eps, periodic):
    """Where a ray that missed every facet goes: ``(-1, x, y, z)`` to go on from (x, y, z), or ``(fate, 0, 0, 0)``.

    It leaves through the top (ESCAPED), the bottom (LOST, or SUNK from
    inside) or a side. Through a side of a periodic tile it re-enters through
    the opposite side, a hair outside it, so that the boundary edge is
    crossed inside the next query, not at tnear; on a finite patch it is LOST.
    """
    t_z = ((z_top - z_bottom if dz > 0 else 0.0) + (z_bottom - oz)) / dz  # where it meets the top or bottom plane
    ex, ey = dx * t_z + ox, dy * t_z + oy
    if ex >= 0 and ex <= px and ey >= 0 and ey <= py:  # (false for nan)
        if dz > 0 and not below:
            return ESCAPED, 0.0, 0.0, 0.0
        if dz < 0 and below:
            return SUNK, 0.0, 0.0, 0.0
        return LOST, 0.0, 0.0, 0.0
    if not periodic:
        return LOST, 0.0, 0.0, 0.0  # nothing to wrap into: the ray left the patch
    t_x = ((px if dx > 0 else 0.0) - ox) / dx if dx != 0 else np.inf
    t_y = ((py if dy > 0 else 0.0) - oy) / dy if dy != 0 else np.inf
    t_side = max(min(t_x, t_y), 0.0)
    if t_side == np.inf:  # vertical, from outside the tile (an offset origin at an edge): fold x, y back
        t_side = 0.0
    wx, wy, wz = ox + t_side * dx, oy + t_side * dy, oz + t_side * dz
    wx = (0.0 if dx > 0 else px) if t_x <= t_side and dx != 0 else np.mod(wx, px)
    wy = (0.0 if dy > 0 else py) if t_y <= t_side and dy != 0 else np.mod(wy, py)
    return -1, wx - eps * dx, wy - eps * dy, wz - eps * dz


@numba.njit(nogil=True, cache=True, error_model="numpy")
def _on_plane(planes, f, ox, oy, oz, dx, dy, dz):
    """Where a ray meets the plane of facet ``f``, in float64: ``(point, unit normal, cos_in = n . d)``."""
    nx, ny, nz, c = planes[f, 0], planes[f, 1], planes[f, 2], planes[f, 3]
    cos_in = nx * dx + ny * dy + nz * dz
    t = (c - (nx * ox + ny * oy + nz * oz)) / cos_in
    t = t if t > 0.0 or t != t else 0.0  # (max(t, 0), nan kept)
    return dx * t + ox, dy * t + oy, dz * t + oz, nx, ny, nz, cos_in
