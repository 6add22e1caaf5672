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

Known pitfalls: Embree works in float32 with tnear = 0 (hence normalised tile
coordinates and the offset); rays may report a hit twice on a shared edge
(Embree #188), and robust mode is used so that shared edges are watertight.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh

from .mesh import Tile
from .vec import dot

MAX_WRAPS = 1024  # bound on tile crossings per trace; beyond it a ray is `unresolved`
_embree_dtype = np.float32  # embree takes float32 origins and directions only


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

    def __init__(self, tile: Tile, robust: bool = True):
        self.tile = tile
        self.scene = rtcore_scene.EmbreeScene(robust=robust)
        self._geometry = TriangleMesh(
            self.scene,
            np.ascontiguousarray(tile.mesh.vertices, dtype=_embree_dtype),
            np.ascontiguousarray(tile.mesh.faces, dtype=np.int32),
        )
        # The first query commits (builds the BVH); do it here, on one thread.
        self.scene.run(np.zeros((1, 3), _embree_dtype), np.array([[0, 0, -1]], _embree_dtype))

    def intersect(self, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """Raw Embree query: facet index of the first hit or -1. ``(n, 3), (n, 3) -> (n,)``"""
        return self.scene.run(
            np.ascontiguousarray(origins, dtype=_embree_dtype),
            np.ascontiguousarray(directions, dtype=_embree_dtype),
        )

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
        period = np.array(tile.period)
        px, py = tile.period
        eps = tile.epsilon
        n = len(origins)
        o = np.asarray(origins, dtype=float)
        d = np.asarray(directions, dtype=float)
        ex = None if exclude is None else np.array(exclude, dtype=np.int64)
        submerged = None if inside is None else np.asarray(inside, dtype=bool)
        active = np.arange(n)
        none, nowhere = np.zeros(0, np.int64), np.zeros((0, 3))  # so that zero rays concatenate too
        hits, prims, points, normals, escaped = [none], [none.astype(np.int32)], [nowhere], [nowhere], [none]
        sunk = [none]
        segments = self_hits = 0
        # Row selection below uses take/compress: 3-8x faster than fancy indexing.
        # A for loop, not a while: every ray ends within MAX_WRAPS crossings.
        for crossing in range(MAX_WRAPS):
            m = len(active)
            if m == 0:
                break
            da = d if crossing == 0 else d.take(active, axis=0)  # later passes hold a reordered subset
            prim = self.intersect(o, da)
            segments += m
            got = prim >= 0

            # Hits: recompute the point on the facet's plane in float64.
            i_hit = np.flatnonzero(got)
            all_hit = len(i_hit) == m
            f = prim if all_hit else prim.take(i_hit)
            plane = tile.planes.take(f, axis=0)
            nf = plane[:, :3]
            oh, dh = (o, da) if all_hit else (o.take(i_hit, axis=0), da.take(i_hit, axis=0))
            cos_in = dot(nf, dh)
            with np.errstate(divide="ignore", invalid="ignore"):
                t = (plane[:, 3] - dot(nf, oh)) / cos_in
            point = dh * np.maximum(t, 0.0)[:, None]
            point += oh  # (in place: one temporary fewer, the same sums)
            own = np.zeros(len(f), bool) if ex is None else f == ex.take(active.take(i_hit))
            self_hits += int(np.count_nonzero(own))
            if submerged is None:
                front = (cos_in < 0) & ~own  # a back-face hit means the ray got under the surface
            else:  # from below, the back face is the one a ray inside meets
                front = ((cos_in < 0) != submerged.take(active.take(i_hit))) & ~own
            if front.all():
                hits.append(active.take(i_hit))
                prims.append(f)
                points.append(point)
                normals.append(nf)
            else:
                hits.append(active.take(i_hit.compress(front)))
                prims.append(f.compress(front))
                points.append(point.compress(front, axis=0))
                normals.append(nf.compress(front, axis=0))

            # Misses leave the tile through the top (escape), the bottom (lost
            # under the surface) or a side (wrap). Test the likely exit first:
            # where the ray meets the top (rising) or bottom (falling) plane.
            i_miss = np.flatnonzero(~got)
            om, dm = (o, da) if len(i_miss) == m else (o.take(i_miss, axis=0), da.take(i_miss, axis=0))
            dz = dm[:, 2]
            with np.errstate(divide="ignore", invalid="ignore"):
                t_z = ((dz > 0) * (tile.z_top - tile.z_bottom) + (tile.z_bottom - om[:, 2])) / dz  # +-inf if dz = 0
                exit_xy = dm[:, :2] * t_z[:, None]  # nan or inf when dz = 0: not inside
                exit_xy += om[:, :2]
            inside = (exit_xy[:, 0] >= 0) & (exit_xy[:, 0] <= px) & (exit_xy[:, 1] >= 0) & (exit_xy[:, 1] <= py)
            up = inside & (dz > 0)
            if submerged is not None:
                below = submerged.take(active.take(i_miss))
                sunk.append(active.take(i_miss.compress(inside & (dz < 0) & below)))
                up &= ~below
            escaped.append(active.take(i_miss.compress(up)))
            i_wrap = np.flatnonzero(~inside)  # (inside & falling: lost, unless in the substrate: sunk)
            if not tile.periodic:
                i_wrap = i_wrap[:0]  # nothing to wrap into: the ray left the patch and is lost

            # Wrapped rays re-enter through the opposite side, a hair outside
            # it, so the boundary edge is crossed inside the query, not at tnear.
            ow, dw = om.take(i_wrap, axis=0), dm.take(i_wrap, axis=0)
            dxy = dw[:, :2]
            with np.errstate(divide="ignore", invalid="ignore"):
                t_xy = ((dxy > 0) * period - ow[:, :2]) / dxy  # +-inf or nan where d = 0
            t_xy[dxy == 0] = np.inf
            t_side = np.maximum(np.minimum(t_xy[:, 0], t_xy[:, 1]), 0.0)  # (not .min(axis=1): 40x slower)
            # A vertical ray that started outside the tile (an offset origin at an
            # edge) never reaches a side: it only needs its x, y folded back.
            t_side[np.isinf(t_side)] = 0.0
            t_side = t_side[:, None]
            ow += t_side * dw
            leaving = (t_xy <= t_side) & (dxy != 0)
            ow[:, :2] = np.where(leaving, np.where(dxy > 0, 0.0, period), np.mod(ow[:, :2], period))
            ow -= eps * dw

            wrapped = active.take(i_miss.take(i_wrap))
            if ex is not None:
                ex[wrapped] = -1  # in the next tile the same facet index is another facet
            if not own.any():  # the common case: skip the (strided, slow) selections below
                active, o = wrapped, ow
                continue
            # Self-hits: step off the facet again and retry from there.
            step = nf.compress(own, axis=0)
            if submerged is not None:  # rays inside step off the facet downward, into the substrate
                step = step * np.where(submerged.take(active.take(i_hit.compress(own))), -1.0, 1.0)[:, None]
            o_own = point.compress(own, axis=0) + eps * step
            active = np.concatenate([wrapped, active.take(i_hit.compress(own))])
            o = np.concatenate([ow, o_own])
        # Rays still active after MAX_WRAPS are among the lost.
        hit = np.concatenate(hits)
        escaped = np.concatenate(escaped)
        sunk = np.concatenate(sunk)
        done = np.zeros(n, bool)
        done[hit] = True
        done[escaped] = True
        done[sunk] = True
        return Trace(
            hit=hit,
            prim=np.concatenate(prims),
            point=np.concatenate(points),
            normal=np.concatenate(normals),
            escaped=escaped,
            lost=np.flatnonzero(~done),
            segments=segments,
            self_hits=self_hits,
            sunk=sunk,
        )


def resolve_threads(threads: int) -> int:
    """``threads = 0`` means every core this process may use."""
    if threads > 0:
        return threads
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1
