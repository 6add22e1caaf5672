"""The gonioreflectometer: an incident cell's rays through their bounces into outgoing bins.

For incident cell i on one realisation of the surface, rays start above the
surface (:mod:`gonio.rays`) and reflect at mirror facets up to
``max_bounces`` times; a ray that escapes after k reflections is binned by
its direction into outgoing cell j and counted in bounce order k, in the
tally of the piece of surface it first met (:mod:`gonio.estimate`,
:mod:`gonio.realisations`). Then (DESIGN §3)

    f_ij = (power leaving into j / power launched) / P_j,

with a Monte Carlo and a surface standard error from the same sums. Without
Fresnel every weight is 1 and the sums are counts; with it
(:class:`gonio.effects.Optics`) a ray's weight per channel is the product of
the facet reflectances along its path, and the rest is `absorbed`.

A ray still bouncing after ``max_bounces`` reflections is `trapped`
(with ``max_bounces = 1`` that is exactly the masking of microfacet theory);
one lost in a crack or stopped by a bounded loop is `unresolved`, and so is
one that leaves a finite patch (``boundary = "finite"``) sideways.

The unit of work is one incident cell on one realisation (:class:`CellJob`);
:mod:`gonio.run` runs the units of a scene on threads or Dask and adds the
realisations of each cell together.
"""

from __future__ import annotations

import threading
import time
import weakref
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from .binning import Partition
from .effects import Optics
from .estimate import Estimates, Moments, lobe_bins, relative_error
from .mesh import build_tile
from .pooling import images_of, pool
from .rays import primary_rays, sobol_dimensions, sobol_rays, stream_of, substream
from .realisations import Pieces
from .scene import Scene
from .schema import FINITE_MARGIN, SOBOL_REPLICATES
from .table import BRDFTable
from .tally import Tally
from .tracer import Tracer
from .vec import rotate_z

BATCH = 1 << 18  # rays traced together; bounds memory at ~100 MB per thread
RINGS = 6  # elevations of incidence a calibration traces at most
ACHROMATIC = Optics(np.array(["1"]))  # one channel, F = 1


_WARMING = threading.Lock()
_WARMED: weakref.WeakSet = weakref.WeakSet()  # the tracers whose path has been traced once in this process


class Cancelled(Exception):
    """A cell stopped early because the run is being interrupted."""


@dataclass
class CellResult:
    """What one incident cell on one realisation produced: its moments, and its estimates on their own."""

    cell: int
    realisation: int
    moments: Moments
    P: np.ndarray  # (n_out,) projected solid angles of the outgoing cells
    estimator: str = "none"  # how the surface error is told (Pieces.estimator)

    @cached_property
    def estimates(self) -> Estimates:
        return self.moments.estimate(self.P, self.estimator)

    @property
    def brdf(self) -> np.ndarray:  # (n_out, C)
        return self.estimates.brdf

    @property
    def stderr(self) -> np.ndarray:  # (n_out, C), Monte Carlo
        return self.estimates.stderr

    @property
    def stderr_surface(self) -> np.ndarray:  # (n_out, C)
        return self.estimates.stderr_surface

    @property
    def energy(self) -> dict:  # term -> (C,), "by_bounce" -> (max_bounces, C)
        return self.estimates.energy

    @property
    def btdf(self) -> np.ndarray | None:
        return self.estimates.btdf

    @property
    def btdf_stderr(self) -> np.ndarray | None:
        return self.estimates.btdf_stderr

    @property
    def rays(self) -> int:
        return self.moments.rays

    @property
    def segments(self) -> int:
        return self.moments.segments

    @property
    def seconds(self) -> float:
        return self.moments.seconds


ONE_PIECE = Pieces("measured", 1, (1, 1), (1.0, 1.0), (float("nan"), float("nan")))  # no surface error


@dataclass
class CellJob:
    """One incident cell on one realisation of the surface: everything it needs but the tracer.

    ``rays``: this unit's share of the cell's rays (the first round, with
    ``target_error``; ``max_rays`` bounds it). ``target_error`` applies to
    this unit's own error (:class:`gonio.run.Run` scales the scene's target by
    sqrt(realisations)), of ``target_kind`` "mc" or "surface".
    ``first_piece``: the index of this realisation's first block among all
    pieces of the run (:data:`gonio.estimate.GROUPS`).
    """

    incident: Partition
    outgoing: Partition
    cell: int
    rays: int
    max_bounces: int
    rng: np.random.SeedSequence
    margin: float = FINITE_MARGIN
    optics: Optics = ACHROMATIC
    target_error: float | None = None
    max_rays: int | None = None
    sampler: str = "random"
    relative: bool = False
    pieces: Pieces = field(default_factory=lambda: ONE_PIECE)
    realisation: int = 0
    target_kind: str = "mc"
    by_order: bool = False  # tally the bins by scattering order too (effects.brdf_by_order)

    @property
    def first_piece(self) -> int:
        return self.realisation * self.pieces.per_realisation

    def tally(self) -> Tally:
        return Tally(
            self.outgoing.n,
            self.max_bounces,
            len(self.optics.channels),
            self.pieces.per_realisation,
            self.optics.transmission,
            self.by_order,
        )

    def run(self, tracer: Tracer, stop: threading.Event | None = None, map: Callable = map) -> CellResult:
        """Trace the unit (see the module docstring); ``tracer`` is this realisation's surface.

        Its rays come in batches of at most :data:`BATCH`, each from its own
        generator (:func:`gonio.rays.substream` of the unit's stream) into its
        own tally; ``map`` runs the batches of a round (an executor's ``map``
        spreads one big cell over threads) and the tallies are added in batch
        order, so the result is the same however the batches ran. ``stop``,
        when set, ends the unit at its next batch with :class:`Cancelled`.

        With ``target_error``, rounds of ``rays`` follow one another until
        the relative error of the bins holding 90% of the reflected energy
        (:func:`gonio.estimate.relative_error`, worst channel) is at most the
        target, or ``max_rays`` are spent, or (surface target) the surface
        part of that error alone is above the target. Stopping on an
        estimated error favours runs whose noise happened to look small;
        checking after whole rounds keeps that bias well below the error.
        """
        self._warm_up(tracer)
        seed = stream_of(self.rng)
        if self.sampler == "sobol":
            return self._sobol(tracer, seed, stop, map)
        tally = self.tally()

        def batch(job: tuple[int, int]) -> tuple[Tally, int]:
            k, n = job
            if stop is not None and stop.is_set():
                raise Cancelled
            start = time.perf_counter()
            generator = substream(seed, k)
            part = self.tally()
            o, d = primary_rays(tracer.tile, self.incident, self.cell, n, generator, self.margin)
            segments = _follow(tracer, self, o, d, part, generator)
            part.seconds = time.perf_counter() - start
            return part, segments

        segments = launched = batches = 0
        target, rays = self.target_error, self.rays
        budget = rays if target is None else max(self.max_rays or rays, rays)
        while launched < budget:
            if target is not None and launched >= rays:
                worst, floor = self._errors(Moments.of(tally, launched, segments, self.first_piece))
                if worst <= target:
                    break
                if self.target_kind == "surface" and floor > target and 2 * floor * floor > worst * worst:
                    break  # the surface part alone is above the target and dominates: rays cannot reach it
            size = min(rays, budget - launched)  # one round
            jobs = [(batches + j, min(BATCH, size - first)) for j, first in enumerate(range(0, size, BATCH))]
            for part, used in map(batch, jobs):
                tally.merge(part)
                segments += used
            launched, batches = launched + size, batches + len(jobs)
        return self._result(Moments.of(tally, launched, segments, self.first_piece))

    def _warm_up(self, tracer: Tracer) -> None:
        """Trace a few rays of this unit's path, once per surface and process, before any batch is timed.

        numba compiles the loops on their first call (seconds, on a new
        install) or loads them from its disk cache; that work belongs to no
        cell, and without this it landed in the first cell of each thread.
        The rays come from a generator of their own and go to a tally that
        is thrown away: the unit's own rays and results are untouched.
        """
        with _WARMING:
            if tracer in _WARMED:
                return
            generator = np.random.default_rng(0)
            if self.sampler == "sobol":
                dims = sobol_dimensions(self.incident)
                o, d = sobol_rays(tracer.tile, self.incident, self.cell, generator.random((64, dims)), self.margin)
            else:
                o, d = primary_rays(tracer.tile, self.incident, self.cell, 64, generator, self.margin)
            _follow(tracer, self, o, d, self.tally(), generator)
            _WARMED.add(tracer)

    def _result(self, moments: Moments) -> CellResult:
        return CellResult(
            self.cell, self.realisation, moments, self.outgoing.projected_solid_angle, self.pieces.estimator
        )

    def _errors(self, moments: Moments) -> tuple[float, float]:
        """The unit's error against its target, and the surface part of it alone (nan for an "mc" target).

        Both are relative errors of the bins holding 90% of the reflected
        (and transmitted) energy, worst channel (:func:`target_errors`).
        """
        e = self._result(moments).estimates
        pairs = [(e.brdf, e.stderr, e.stderr_surface)]
        if e.btdf is not None:  # the transmitted lobe counts as much as the reflected one
            pairs.append((e.btdf, e.btdf_stderr, e.btdf_stderr_surface))
        return target_errors(pairs, self.outgoing.projected_solid_angle, self.target_kind)

    def _sobol(self, tracer, seed, stop, map) -> CellResult:
        """The unit with randomised quasi-Monte Carlo rays: scrambled Sobol points (scipy.stats.qmc).

        The ``rays`` are :data:`SOBOL_REPLICATES` independent scrambles of a
        Sobol point set in [0, 1)^4 (origin and direction,
        :func:`gonio.rays.sobol_rays`) of ``rays / 16`` points each, a power
        of 2. Each replicate is an unbiased estimate; the table holds their
        mean, and its Monte Carlo error is their spread over sqrt(16) (Owen
        1997), since QMC points are not independent and the error formula of
        plain Monte Carlo would not hold. Replicate r scrambles with
        :func:`gonio.rays.substream` r of the unit; ``map`` runs them.
        """
        from scipy.stats import qmc  # here: scipy.stats takes ~1 s to import, the Sobol sampler alone needs it

        R, n = SOBOL_REPLICATES, self.rays // SOBOL_REPLICATES
        dims = sobol_dimensions(self.incident)

        def replicate(r: int) -> tuple[Tally, int]:
            if stop is not None and stop.is_set():
                raise Cancelled
            start = time.perf_counter()
            generator = substream(seed, r)
            points = qmc.Sobol(dims, scramble=True, seed=generator).random_base2(int(np.log2(n)))
            tally, segments = self.tally(), 0
            for first in range(0, n, BATCH):
                o, d = sobol_rays(tracer.tile, self.incident, self.cell, points[first : first + BATCH], self.margin)
                segments += _follow(tracer, self, o, d, tally, generator)
            tally.seconds = time.perf_counter() - start
            return tally, segments

        parts = list(map(replicate, range(R)))
        total = self.tally()
        for tally, _ in parts:
            total.merge(tally)
        segments = sum(s for _, s in parts)
        return self._result(Moments.of(total, self.rays, segments, self.first_piece, [t for t, _ in parts]))


def target_errors(pairs, P: np.ndarray, kind: str) -> tuple[float, float]:
    """The largest relative error of ``kind`` ("mc" or "surface") over the bins holding 90% of the energy,
    and the surface part of it alone (nan for "mc"). ``pairs``: (value, mc, surface) ``(n_out, C)`` arrays."""
    worst = floor = 0.0
    for value, mc, surface in pairs:
        error = mc if kind == "mc" else surface
        worst = max(worst, np.nanmax(relative_error(value[None], error[None], P), initial=0.0))
        if kind == "surface":
            part = np.sqrt(np.maximum(surface**2 - mc**2, 0.0))
            floor = max(floor, np.nanmax(relative_error(value[None], part[None], P), initial=0.0))
    return float(worst), float(floor) if kind == "surface" else float("nan")


def trace_cell(
    tracer: Tracer,
    incident: Partition,
    outgoing: Partition,
    cell: int,
    rays: int,
    max_bounces: int,
    rng: np.random.Generator | np.random.SeedSequence,
    stop: threading.Event | None = None,
    margin: float = FINITE_MARGIN,
    optics: Optics = ACHROMATIC,
    **job,
) -> CellResult:
    """Simulate one incident cell on ``tracer``'s surface: :meth:`CellJob.run` of a job built from the arguments.

    ``job``: the other :class:`CellJob` fields (``target_error``, ``sampler``, ``pieces``, ...).
    """
    return CellJob(incident, outgoing, cell, rays, max_bounces, stream_of(rng), margin, optics, **job).run(tracer, stop)


def _follow(tracer: Tracer, job: CellJob, o: np.ndarray, d: np.ndarray, tally: Tally, rng) -> int:
    """Trace rays from origins ``o`` along ``d`` through their bounces into ``tally``; the Embree segments used.

    Each ray belongs to the piece of surface it first meets (its origin's,
    if it meets none). ``job.relative``: bin each escaping ray by its
    azimuth from its own incident direction, phi_o - phi_i (the isotropic
    reduction). With transmission (:meth:`gonio.effects.Optics.split`)
    every hit splits a ray into a reflected and a refracted one, weighted
    by F and 1 - F.
    """
    optics, outgoing, max_bounces = job.optics, job.outgoing, job.max_bounces
    weighted, tile = optics.weighted, tracer.tile
    w = np.ones((len(o), len(optics.channels))) if weighted else None
    phi_i = np.arctan2(-d[:, 1], -d[:, 0]) if job.relative else None
    inside = np.zeros(len(o), bool) if optics.transmission else None
    # Copies of one primary ray may meet in a bin: their weights add before squaring (settle).
    primary = np.arange(len(o)) if optics.transmission else None
    exclude, segments, piece = None, 0, None
    for bounce in range(max_bounces + 1):
        tr = tracer.trace(o, d, exclude, inside)
        segments += tr.segments
        if bounce == 0:
            piece = job.pieces.first_met(o, tr.hit, tr.point, tile.period)
            tally.launch(piece)
            tally.add("unresolved", tr.escaped, w, piece)  # a downward ray cannot escape; count, never hide
        else:
            tally.escape(bounce, outgoing.cell_of(_frame(d, tr.escaped, phi_i)), tr.escaped, w, piece, primary)
            if inside is not None and len(tr.sunk):
                below = _frame(d, tr.sunk, phi_i) * np.array([1.0, 1.0, -1.0])  # mirrored onto the upper cells
                tally.sink(bounce, outgoing.cell_of(below), tr.sunk, w, piece, primary)
        tally.add("unresolved", tr.lost, w, piece)
        if bounce == max_bounces:
            tally.add("trapped", tr.hit, w, piece)
            break
        if len(tr.hit) == 0:
            break
        d, n, point = d.take(tr.hit, axis=0), tr.normal, tr.point
        piece = piece.take(tr.hit)
        if weighted:
            w = w.take(tr.hit, axis=0)
        if phi_i is not None:
            phi_i = phi_i.take(tr.hit)
        exclude = tr.prim
        if inside is not None:
            inside, primary = inside.take(tr.hit), primary.take(tr.hit)
            d, w, inside, keep = optics.split(d, n, w, inside)
            n, point, exclude, primary, piece = (
                n.take(keep, axis=0),
                point.take(keep, axis=0),
                exclude.take(keep),
                primary.take(keep),
                piece.take(keep),
            )
            phi_i = None if phi_i is None else phi_i.take(keep)
            side = np.where(inside, -1.0, 1.0)[:, None]  # offset to the side the ray now travels in
            o = point + side * tile.epsilon * n
            continue
        d, kept = optics.scatter(d, n, rng)
        if weighted:
            tally.absorb(w * (1 - kept), piece)
            w = w * kept
        o = point + tile.epsilon * n
    tally.settle()
    return segments


def _frame(d: np.ndarray, rays: np.ndarray, phi_i: np.ndarray | None) -> np.ndarray:
    """Directions of ``rays``, turned to azimuths from their own incidence when ``phi_i`` is given."""
    out = d.take(rays, axis=0)
    return out if phi_i is None else rotate_z(out, -phi_i.take(rays))


def calibrate(scene: Scene, rays: int = 50_000) -> dict:
    """Time the scene on this machine: build its mesh, trace a cell of each elevation on one thread.

    The cells: one per distinct theta of the incident cells (at most
    :data:`RINGS`, the most normal and the most grazing among them), each
    with ``rays`` rays. Returns rays, seconds, rays_per_second, segments_per_ray and setup_seconds
    (surface, mesh and Embree scene), for :meth:`gonio.plan.Plan.calibrated`;
    and ``surface_floor``: per calibration cell, the surface part of the
    relative error that one realisation leaves however many rays it gets
    (from the pieces of the calibration's rays; nan where the surface error
    is unknown). Where the table is pooled over the material's symmetries
    (:mod:`gonio.pooling`), the images of these cells are traced too and
    the errors are those of the pooled table (reciprocity aside, which could
    only lower them).
    """
    began = time.perf_counter()
    hf = scene.heightfield()
    tracer = Tracer(build_tile(hf))
    setup = time.perf_counter() - began
    if setup < 5.0:  # once more, warm: the first build also loads compiled code, which a run pays once
        began = time.perf_counter()
        Tracer(build_tile(scene.heightfield()))
        setup = time.perf_counter() - began
    incident, outgoing = scene.incident_partition(), scene.receiver_partition(hf)
    optics = Optics.from_effects(scene.effects)
    pieces = Pieces.of(scene.surface, hf, outgoing.n * len(optics.channels) * (2 if optics.transmission else 1))
    rays = min(rays, scene.simulation["rays_per_cell"])
    wanted = scene.incident_cells()
    theta = incident.theta_center[wanted]
    rings = np.unique(np.round(theta, 6))  # one cell per elevation, at most RINGS of them, the extremes included
    rings = rings[np.unique(np.linspace(0, len(rings) - 1, min(RINGS, len(rings))).round().astype(int))]
    cells = sorted({int(wanted[np.argmin(np.abs(theta - ring))]) for ring in rings})
    margin, bounces = scene.surface.get("margin", FINITE_MARGIN), scene.simulation["max_bounces"]
    rng = np.random.default_rng(0)
    images = images_of(scene.surface, scene.effects, incident, outgoing, hf.periodic)
    images = None if images is None else images.spatial()
    traced = cells if images is None else sorted({int(k) for c in cells for k in images.incident[:, c]})
    jobs = {
        c: CellJob(
            incident,
            outgoing.cells(c),
            c,
            rays,
            bounces,
            stream_of(rng),
            margin,
            optics,
            pieces=pieces,
            target_kind="surface",
            relative=scene.effects["symmetry"] == "isotropic",
        )
        for c in traced
    }
    results = {c: job.run(tracer) for c, job in jobs.items()}
    seconds = sum(r.seconds for r in results.values())  # the batches' own time: not numba's first compilation
    if images is None:
        errors = [jobs[c]._errors(results[c].moments) for c in cells]
        rows = [(results[c].brdf, results[c].stderr, results[c].stderr_surface) for c in cells]
    else:  # the cells' images traced too: the errors of the table pooled over them
        table = BRDFTable.empty(incident, outgoing, optics.channels, bounces, "", optics.transmission)
        for c, r in results.items():
            table.store(c, r.estimates, r.moments)
        pool(table, images, pieces.estimator)
        P = outgoing.projected_solid_angle
        rows = [(table.brdf[c], table.stderr[c], table.stderr_surface[c]) for c in cells]
        errors = [target_errors([row], P, "surface") for row in rows]
    began = time.perf_counter()  # a unit's own cost, apart from its rays: a unit of a few rays
    small = CellJob(incident, outgoing.cells(cells[0]), cells[0], 64, bounces, stream_of(rng), margin, optics)
    small = small.run(tracer).estimates
    unit = time.perf_counter() - began
    total = rays * len(traced)
    return {
        "rays": total,
        "rays_per_cell": rays,
        "seconds": seconds,
        "rays_per_second": total / seconds,
        "segments_per_ray": sum(r.segments for r in results.values()) / total,
        "setup_seconds": setup,
        "cells": cells,
        "traced_cells": len(traced),
        "pooled": images is not None,
        "unit_seconds": unit,
        "surface_error": [e for e, _ in errors] if pieces.estimable else None,
        "surface_floor": [f for _, f in errors] if pieces.estimable else None,
        "bin_parts": _bin_parts(rows, [outgoing.cells(c).projected_solid_angle for c in cells])
        if pieces.estimable
        else None,
    }


def _bin_parts(rows, P: list[np.ndarray]) -> list[list[float]]:
    """Per lobe bin of the calibration cells: the relative surface part and the relative Monte Carlo part.

    ``rows``: (value, mc, surface) ``(n_out, C)`` per cell, ``P`` each cell's
    ``(n_out,)`` projected solid angles (its own cells on the rgl layout);
    returns ``[a, m]``, two lists over the bins holding 90% of each cell's energy.
    """
    a, m = [], []
    for (value, mc, surface), P_cell in zip(rows, P, strict=True):
        lobe = lobe_bins(value[None], P_cell)[0] & (value > 0)
        part = np.sqrt(np.maximum(surface**2 - mc**2, 0.0))
        a += (part[lobe] / value[lobe]).tolist()
        m += (mc[lobe] / value[lobe]).tolist()
    return [a, m]
