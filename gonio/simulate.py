"""The gonioreflectometer: incident cell -> rays -> bounces -> outgoing bins.

For incident cell i, ``rays_per_cell`` rays start on the plane above the
surface with origins uniform over the period and directions sampled in the
cell with density proportional to cos(theta_i) (stratified), each carrying
equal power. A ray reflects at mirror facets up to ``max_bounces`` times; a
ray that escapes after k reflections is binned by its direction into
outgoing cell j and counted in bounce order k. Then (DESIGN §3)

    f_ij = (power leaving into j / power launched) / P_j,

and its standard error follows from the per-bin sums of the ray weights
(``w`` and ``w^2``) as for a mean of independent rays; the stratification of
directions only lowers the true error, so the bars err on the safe side.
Without Fresnel every weight is 1 and the sums are counts; with it
(:class:`gonio.effects.Optics`) a ray's weight per channel is the product of
the facet reflectances along its path, and the rest is `absorbed`.

A ray still bouncing after ``max_bounces`` reflections is `trapped`
(with ``max_bounces = 1`` that is exactly the masking of microfacet theory);
one lost in a crack or stopped by a bounded loop is `unresolved`, and so is
one that leaves a finite patch (``boundary = "finite"``) sideways.

Incident cells run in parallel threads (Embree and numpy release the GIL);
each has its own random stream spawned from the scene seed, so results do not
depend on the thread count or on the order in which cells finish.
"""

from __future__ import annotations

import ctypes
import signal
import threading
import time
from collections import Counter
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor, as_completed
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numba
import numpy as np
from tqdm import tqdm

from .binning import Directions, Partition
from .effects import Optics
from .errors import GonioError
from .mesh import Tile, build_tile
from .plan import check_memory, make_plan, resolve_threads
from .scene import FINITE_MARGIN, SOBOL_REPLICATES, Scene, ray_cap
from .table import BRDFTable, TableWriter, partial_path, relative_error
from .tracer import Tracer
from .vec import rotate_z

BATCH = 1 << 18  # rays traced together; bounds memory at ~100 MB per thread
ORIGIN_GRID = 64  # origins come bucket by bucket on a 64 x 64 grid: coherent rays, ~2x Embree speed
ACHROMATIC = Optics(np.array(["1"]))  # one channel, F = 1

_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # glibc's mallopt parameters (malloc.h)


def _reuse_freed_memory() -> None:
    """Have malloc keep the memory of freed ray arrays for the next batch, not give it back to the kernel.

    Each bounce of a batch allocates and frees arrays of up to a few MB.
    glibc adapts its thresholds to what the process freed before; until
    they settle, or in a worker thread whose heap they do not suit, freed
    memory goes back to the kernel and the next batch faults its pages in
    again (fresh, zeroed). Measured at 512^2: 0.02 page faults per primary
    ray in a fresh ``gonio simulate`` (4% of its CPU time), 0.03-0.05 in a
    worker thread started after other work (7-11%). Fixed thresholds keep
    the memory in the process: arrays up to 32 MiB (glibc's ceiling) come
    from the heap, and a heap gives memory back only above 64 MiB free.
    The peak memory grows a little (there: 368-375 MiB against 350, 2
    threads). Without glibc's ``mallopt`` (macOS, Windows) this does nothing.
    """
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (AttributeError, OSError, TypeError):
        return
    mallopt(_M_MMAP_THRESHOLD, 32 << 20)
    mallopt(_M_TRIM_THRESHOLD, 64 << 20)


_reuse_freed_memory()


@dataclass
class CellResult:
    """What one incident cell produced; arrays over outgoing cells and channels."""

    cell: int
    brdf: np.ndarray  # (n_out, C)
    stderr: np.ndarray  # (n_out, C)
    energy: dict  # term -> (C,), "by_bounce" -> (max_bounces, C)
    rays: int
    segments: int
    seconds: float
    btdf: np.ndarray | None = None  # (n_out, C) on the lower hemisphere, with transmission
    btdf_stderr: np.ndarray | None = None


def _bucket_corners(g: int) -> tuple[np.ndarray, np.ndarray]:
    """Lower-left corners, in bucket units, of a g x g grid visited row by row, serpentine."""
    iy, ix = np.divmod(np.arange(g * g), g)
    ix = np.where(iy % 2 == 1, g - 1 - ix, ix)
    return ix.astype(float), iy.astype(float)


_BUCKETS = _bucket_corners(ORIGIN_GRID)


def uniform_origins(period: tuple[float, float], n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` independent uniform points over the period, listed in spatial order.

    Bucket counts on a ``ORIGIN_GRID`` x ``ORIGIN_GRID`` grid are drawn (those of
    n uniform bucket choices: multinomial) and each point is uniform in its bucket: as a set
    these are exactly ``n`` iid uniform points, but neighbours in the list are
    neighbours on the surface, which keeps Embree's traversal coherent.

    Returns
    -------
    (n, 2) float
    """
    g = ORIGIN_GRID
    counts = np.bincount(rng.integers(0, g * g, n), minlength=g * g)  # multinomial bucket counts
    xy = rng.random((n, 2))
    _into_buckets(xy, counts, *_BUCKETS, period[0] / g, period[1] / g)
    return xy


@numba.njit(nogil=True, cache=True)
def _into_buckets(xy, counts, corner_x, corner_y, size_x, size_y):
    """In place: the points, ``counts[b]`` by ``counts[b]``, move from [0, 1)^2 into bucket ``b``."""
    i = 0
    for b in range(len(counts)):
        for _ in range(counts[b]):
            xy[i, 0] = (xy[i, 0] + corner_x[b]) * size_x
            xy[i, 1] = (xy[i, 1] + corner_y[b]) * size_y
            i += 1


def primary_rays(
    tile: Tile, incident: Partition, cell: int, n: int, rng: np.random.Generator, margin: float = FINITE_MARGIN
):
    """Rays launched for an incident cell: origins on the top plane, travelling along ``-wi``.

    Origins and directions are independent: the directions come in random
    stratum order, the origins in spatial order (:func:`uniform_origins`).
    On a finite patch the rays are aimed at points uniform over the patch
    without a ``margin`` (fraction of each side) at mid height, so that the
    beam's footprint stays inside the patch; each starts on the top plane
    above its aim point.

    Returns
    -------
    origins : (n, 3) float, on the plane z = ``tile.z_top``; uniform over the period if periodic
    directions : (n, 3) float, unit, pointing down
    """
    directions = incident.sample(cell, n, rng)
    return _place(tile, uniform_origins((1.0, 1.0), n, rng), directions, margin), -directions


def sobol_rays(tile: Tile, incident: Partition, cell: int, points: np.ndarray, margin: float = FINITE_MARGIN):
    """Rays from quasi-random ``points`` in [0, 1)^4 (origin, then direction in the cell), as :func:`primary_rays`.

    A collimated (``directions``) cell uses only the first two coordinates.
    Rays are put in spatial order of their origins, for coherent traversal.
    """
    g = ORIGIN_GRID
    ix, iy = (points[:, 0] * g).astype(np.int64), (points[:, 1] * g).astype(np.int64)
    points = points[np.argsort(iy * g + np.where(iy % 2 == 1, g - 1 - ix, ix), kind="stable")]
    if isinstance(incident, Directions):
        directions = np.repeat(incident.centers[cell][None, :], len(points), axis=0)
    else:
        directions = incident.at(np.full(len(points), cell), points[:, 2:4])
    return _place(tile, points[:, :2], directions, margin), -directions


def _place(tile: Tile, xy: np.ndarray, wi: np.ndarray, margin: float) -> np.ndarray:
    """Origins on the top plane from fractions ``xy`` of the period (aim points on a finite patch). ``-> (n, 3)``"""
    period = np.array(tile.period)
    origins = np.empty((len(xy), 3))
    if tile.periodic:
        _on_top_plane(xy, *period, tile.z_top, origins)
        return origins
    origins[:, 2] = tile.z_top
    origins[:, :2] = (margin + (1 - 2 * margin) * xy) * period
    # Mesh heights are centred on z = 0: step back from the aim point to the top plane.
    origins[:, :2] += wi[:, :2] * (tile.z_top / wi[:, 2])[:, None]
    return origins


@numba.njit(nogil=True, cache=True)
def _on_top_plane(xy, px, py, z_top, origins):
    """``origins = (x px, y py, z_top)`` for fractions ``xy`` (n, 2) of the period."""
    for i in range(len(xy)):
        origins[i, 0], origins[i, 1], origins[i, 2] = xy[i, 0] * px, xy[i, 1] * py, z_top


class Cancelled(Exception):
    """A cell stopped early because the run is being interrupted."""


def substream(seed: np.random.SeedSequence, k: int) -> np.random.Generator:
    """The generator of batch (or replicate) ``k`` of a cell whose stream is ``seed``.

    Keyed by position, not drawn in turn: a batch gets the same rays whichever
    thread, process or machine traces it, and in whatever order.
    """
    return np.random.default_rng(np.random.SeedSequence(seed.entropy, spawn_key=(*seed.spawn_key, k)))


def _seed_of(rng: np.random.Generator | np.random.SeedSequence) -> np.random.SeedSequence:
    """A cell's stream: given as such, or drawn from a generator."""
    if isinstance(rng, np.random.SeedSequence):
        return rng
    return np.random.SeedSequence(rng.integers(0, 2**63, 4).tolist())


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
    target_error: float | None = None,
    max_rays: int | None = None,
    sampler: str = "random",
    relative: bool = False,
    map: Callable = map,
) -> CellResult:
    """Simulate one incident cell (see the module docstring).

    The cell's rays come in batches of at most :data:`BATCH`, each from its
    own generator (:func:`substream` of the cell's stream ``rng``) into its
    own tally; ``map`` runs the batches of a round (an executor's ``map``
    spreads one big cell over threads) and the tallies are added in batch
    order, so the result is the same however the batches ran.

    ``stop``, when set, ends the cell at its next batch with :class:`Cancelled`.
    ``margin`` applies to finite patches (:func:`primary_rays`). ``optics``
    says what a hit does to a ray's power; without Fresnel terms no weights
    are carried and every estimate comes from counts.

    With ``target_error``, ``rays`` is the first round: rounds of the same
    size follow until the relative error of the bins holding 90% of the
    reflected energy (:func:`gonio.table.relative_error`, worst channel) is
    at most the target, or ``max_rays`` are spent. Stopping on an estimated
    error favours runs whose noise happened to look small; checking after
    whole rounds keeps that bias well below the error itself.

    ``sampler = "sobol"``: randomised quasi-Monte Carlo rays (:func:`_sobol_cell`).
    ``relative``: outgoing cells in azimuth from each ray's own incidence (``symmetry = "isotropic"``).
    """
    seed = _seed_of(rng)
    if sampler == "sobol":
        return _sobol_cell(
            tracer, incident, outgoing, cell, rays, max_bounces, seed, stop, margin, optics, relative, map
        )
    tile = tracer.tile
    tally = _Tally(outgoing, max_bounces, len(optics.channels))

    def batch(job: tuple[int, int]) -> tuple[_Tally, int]:
        k, n = job
        if stop is not None and stop.is_set():
            raise Cancelled
        start = time.perf_counter()
        generator = substream(seed, k)
        part = _Tally(outgoing, max_bounces, len(optics.channels))
        o, d = primary_rays(tile, incident, cell, n, generator, margin)
        segments = _follow(tracer, optics, o, d, max_bounces, outgoing, part, generator, relative)
        part.seconds = time.perf_counter() - start
        return part, segments

    segments = launched = batches = 0
    budget = rays if target_error is None else max(max_rays or rays, rays)
    while launched < budget:
        if target_error is not None and launched >= rays:
            r = _result(cell, tally, launched, segments, outgoing, optics.transmission)
            P = outgoing.projected_solid_angle
            worst = np.nanmax(relative_error(r.brdf[None], r.stderr[None], P), initial=0.0)
            if r.btdf is not None:  # the transmitted lobe counts as much as the reflected one
                worst = max(worst, np.nanmax(relative_error(r.btdf[None], r.btdf_stderr[None], P), initial=0.0))
            if worst <= target_error:
                break
        size = min(rays, budget - launched)  # one round
        jobs = [(batches + j, min(BATCH, size - first)) for j, first in enumerate(range(0, size, BATCH))]
        for part, used in map(batch, jobs):
            tally.merge(part)
            segments += used
        launched, batches = launched + size, batches + len(jobs)
    return _result(cell, tally, launched, segments, outgoing, optics.transmission)


def _result(cell, tally, rays, segments, outgoing, transmission) -> CellResult:
    """One cell's estimates and energy books from its tally; its seconds: the wall time of its batches, summed."""
    P = outgoing.projected_solid_angle
    brdf, stderr = bin_estimate(tally.sum_w, tally.sum_w2, rays, P)
    btdf, btdf_stderr = bin_estimate(tally.sum_t, tally.sum_t2, rays, P) if transmission else (None, None)
    energy = tally.energy(rays, transmission)
    return CellResult(cell, brdf, stderr, energy, rays, segments, tally.seconds, btdf, btdf_stderr)


def _follow(tracer, optics, o, d, max_bounces, outgoing, tally, rng, relative=False) -> int:
    """Trace rays from origins ``o`` along ``d`` through their bounces into ``tally``; the Embree segments used.

    ``relative``: bin each escaping ray by its azimuth from its own incident
    direction, phi_o - phi_i (the isotropic reduction). With transmission
    (:meth:`gonio.effects.Optics.split`) every hit splits a ray into a
    reflected and a refracted one, weighted by F and 1 - F.
    """
    weighted, tile = optics.weighted, tracer.tile
    w = np.ones((len(o), len(optics.channels))) if weighted else None
    phi_i = np.arctan2(-d[:, 1], -d[:, 0]) if relative else None
    inside = np.zeros(len(o), bool) if optics.transmission else None
    # Copies of one primary ray may meet in a bin: their weights add before squaring (settle).
    primary = np.arange(len(o)) if optics.transmission else None
    exclude, segments = None, 0
    for bounce in range(max_bounces + 1):
        tr = tracer.trace(o, d, exclude, inside)
        segments += tr.segments
        tally.add("unresolved", tr.lost, w)
        if bounce == 0:
            tally.add("unresolved", tr.escaped, w)  # a downward ray cannot escape; count, never hide
        else:
            tally.escape(bounce, outgoing.cell_of(_frame(d, tr.escaped, phi_i)), tr.escaped, w, primary)
            if inside is not None and len(tr.sunk):
                below = _frame(d, tr.sunk, phi_i) * np.array([1.0, 1.0, -1.0])  # mirrored onto the upper cells
                tally.sink(outgoing.cell_of(below), tr.sunk, w, primary)
        if bounce == max_bounces:
            tally.add("trapped", tr.hit, w)
            break
        if len(tr.hit) == 0:
            break
        d, n, point = d.take(tr.hit, axis=0), tr.normal, tr.point
        if weighted:
            w = w.take(tr.hit, axis=0)
        if relative:
            phi_i = phi_i.take(tr.hit)
        exclude = tr.prim
        if inside is not None:
            inside, primary = inside.take(tr.hit), primary.take(tr.hit)
            d, w, inside, keep = optics.split(d, n, w, inside)
            n, point, exclude, primary = (
                n.take(keep, axis=0),
                point.take(keep, axis=0),
                exclude.take(keep),
                primary.take(keep),
            )
            phi_i = None if phi_i is None else phi_i.take(keep)
            side = np.where(inside, -1.0, 1.0)[:, None]  # offset to the side the ray now travels in
            o = point + side * tile.epsilon * n
            continue
        d, kept = optics.scatter(d, n, rng)
        if weighted:
            tally.absorbed += np.sum(w * (1 - kept), axis=0)
            w = w * kept
        o = point + tile.epsilon * n
    tally.settle()
    return segments


def _frame(d: np.ndarray, rays: np.ndarray, phi_i: np.ndarray | None) -> np.ndarray:
    """Directions of ``rays``, turned to azimuths from their own incidence when ``phi_i`` is given."""
    out = d.take(rays, axis=0)
    return out if phi_i is None else rotate_z(out, -phi_i.take(rays))


def _sobol_cell(
    tracer, incident, outgoing, cell, rays, max_bounces, seed, stop, margin, optics, relative, map
) -> CellResult:
    """One incident cell with randomised quasi-Monte Carlo rays: scrambled Sobol points (scipy.stats.qmc).

    The ``rays`` are :data:`SOBOL_REPLICATES` independent scrambles of a
    Sobol point set in [0, 1)^4 (origin and direction, :func:`sobol_rays`)
    of ``rays / 16`` points each, a power of 2. Each replicate is an unbiased
    estimate; the table holds their mean, and its standard error is their
    spread over sqrt(16) (Owen 1997), since QMC points are not independent
    and the error formula of plain Monte Carlo would not hold. Replicate r
    scrambles with :func:`substream` r of the cell; ``map`` runs them.
    """
    from scipy.stats import qmc  # here: scipy.stats takes ~1 s to import, the Sobol sampler alone needs it

    R, n = SOBOL_REPLICATES, rays // SOBOL_REPLICATES
    dims = 2 if isinstance(incident, Directions) else 4

    def replicate(r: int) -> tuple[_Tally, int]:
        if stop is not None and stop.is_set():
            raise Cancelled
        start = time.perf_counter()
        generator = substream(seed, r)
        points = qmc.Sobol(dims, scramble=True, seed=generator).random_base2(int(np.log2(n)))
        tally, segments = _Tally(outgoing, max_bounces, len(optics.channels)), 0
        for first in range(0, n, BATCH):
            o, d = sobol_rays(tracer.tile, incident, cell, points[first : first + BATCH], margin)
            segments += _follow(tracer, optics, o, d, max_bounces, outgoing, tally, generator, relative)
        tally.seconds = time.perf_counter() - start
        return tally, segments

    parts = list(map(replicate, range(R)))
    total = _Tally(outgoing, max_bounces, len(optics.channels))
    for tally, _ in parts:
        total.merge(tally)
    result = _result(cell, total, rays, sum(s for _, s in parts), outgoing, optics.transmission)
    means = np.stack([tally.sum_w for tally, _ in parts]) / n
    means_t = np.stack([tally.sum_t for tally, _ in parts]) / n
    P = outgoing.projected_solid_angle[:, None]
    result.brdf, result.stderr = means.mean(axis=0) / P, means.std(axis=0, ddof=1) / np.sqrt(R) / P
    if optics.transmission:
        result.btdf, result.btdf_stderr = means_t.mean(axis=0) / P, means_t.std(axis=0, ddof=1) / np.sqrt(R) / P
    return result


class _Tally:
    """Sums of one cell's ray weights: per outgoing bin (w and w^2), per bounce, and per fate.

    ``w`` is ``None`` for rays that keep all their power: then every sum is a count.
    """

    def __init__(self, outgoing: Partition, max_bounces: int, channels: int):
        self.n_out = outgoing.n
        self.sum_w = np.zeros((outgoing.n, channels))
        self.sum_w2 = np.zeros((outgoing.n, channels))
        self.sum_t = np.zeros((outgoing.n, channels))  # transmitted, binned on the lower hemisphere
        self.sum_t2 = np.zeros((outgoing.n, channels))
        self.transmitted = np.zeros(channels)
        self._pending = {"w": [], "t": []}  # (primary, bin, weights) of split rays, until settle
        self.by_bounce = np.zeros((max_bounces, channels))
        self.absorbed = np.zeros(channels)
        self.trapped = np.zeros(channels)
        self.unresolved = np.zeros(channels)
        self.seconds = 0.0  # wall time spent tracing these rays (summed over batches run in parallel)

    def merge(self, other: _Tally) -> None:
        self.seconds += other.seconds
        for name in (
            "sum_w",
            "sum_w2",
            "sum_t",
            "sum_t2",
            "transmitted",
            "by_bounce",
            "absorbed",
            "trapped",
            "unresolved",
        ):
            getattr(self, name)[...] += getattr(other, name)

    def energy(self, rays: int, transmission: bool = False) -> dict:
        """The energy books of ``rays`` launched rays (DESIGN §3)."""
        books = {
            "reflected": self.by_bounce.sum(axis=0) / rays,
            "absorbed": self.absorbed / rays,
            "trapped": self.trapped / rays,
            "unresolved": self.unresolved / rays,
            "by_bounce": self.by_bounce / rays,
        }
        if transmission:
            books["transmitted"] = self.transmitted / rays
        return books

    def sink(self, cells, rays, w, primary) -> None:
        """Rays that left through the bottom of the substrate, binned on the lower hemisphere."""
        we = w.take(rays, axis=0)
        self._pending["t"].append((primary.take(rays), cells, we))
        self.transmitted += we.sum(axis=0)

    def settle(self) -> None:
        """Add the pending copies: per (primary ray, bin) first, so that a primary's score is squared whole."""
        for key, (total, squares) in {"w": ("sum_w", "sum_w2"), "t": ("sum_t", "sum_t2")}.items():
            records = self._pending[key]
            if not records:
                continue
            primary, cells, we = (np.concatenate(parts) for parts in zip(*records, strict=True))
            pairs, inverse = np.unique(primary * self.n_out + cells, return_inverse=True)
            scores = np.stack([np.bincount(inverse, weights=we[:, c]) for c in range(we.shape[1])], -1)
            sums, sq = _bin_sums(pairs % self.n_out, scores, self.n_out)
            getattr(self, total)[...] += sums
            getattr(self, squares)[...] += sq
            records.clear()

    def add(self, fate: str, rays: np.ndarray, w: np.ndarray | None) -> None:
        total = getattr(self, fate)
        total += len(rays) if w is None else np.sum(w.take(rays, axis=0), axis=0)

    def escape(self, bounce, cells, rays, w, primary=None) -> None:
        """Rays leaving upward into outgoing ``cells``; ``primary``: the launched ray each is a copy of."""
        if primary is not None:
            we = w.take(rays, axis=0)
            self._pending["w"].append((primary.take(rays), cells, we))
            self.by_bounce[bounce - 1] += we.sum(axis=0)
            return
        if w is None:
            counts = np.bincount(cells, minlength=self.n_out)
            self.sum_w += counts[:, None]
            self.sum_w2 += counts[:, None]
            self.by_bounce[bounce - 1] += len(rays)
            return
        we = w.take(rays, axis=0)
        sums, squares = _bin_sums(cells, we, self.n_out)
        self.sum_w += sums
        self.sum_w2 += squares
        self.by_bounce[bounce - 1] += we.sum(axis=0)


def _bin_sums(cells: np.ndarray, w: np.ndarray, n_bins: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-bin sums of weights ``w`` ``(k, C)`` and of their squares, one bincount for all channels."""
    C = w.shape[1]
    bins = (cells[:, None] * C + np.arange(C)).ravel()  # (bin, channel) pairs, flattened
    sums = np.bincount(bins, weights=w.ravel(), minlength=n_bins * C).reshape(-1, C)
    return sums, np.bincount(bins, weights=(w * w).ravel(), minlength=n_bins * C).reshape(-1, C)


def bin_estimate(sum_w: np.ndarray, sum_w2: np.ndarray, rays: int, P: np.ndarray):
    """f_ij and its standard error from per-bin sums of the ray weights (DESIGN §3).

    Each of the ``rays`` launched rays scores its weight w (power fraction
    carried, per channel) in the bin it leaves through and 0 elsewhere, so
    ``f_j = mean score / P_j`` and the standard error is that of a mean of
    independent scores: ``sqrt((mean(w^2) - mean(w)^2) / (rays - 1)) / P_j``.

    Parameters
    ----------
    sum_w, sum_w2 : (n_out, C) float   sums of w and w^2 of the rays in each bin
    rays : int                         rays launched
    P : (n_out,) float                 projected solid angle of each bin

    Returns
    -------
    brdf, stderr : (n_out, C) float
    """
    mean = sum_w / rays
    var = np.maximum(sum_w2 / rays - mean**2, 0.0) / max(rays - 1, 1)
    return mean / P[:, None], np.sqrt(var) / P[:, None]


def _store(table: BRDFTable, r: CellResult) -> None:
    i = r.cell
    table.brdf[i], table.stderr[i] = r.brdf, r.stderr
    if r.btdf is not None:
        table.btdf[i], table.btdf_stderr[i] = r.btdf, r.btdf_stderr
    for term, values in r.energy.items():
        table.energy[term][i] = values
    table.stats["rays"][i], table.stats["segments"][i] = r.rays, r.segments
    table.stats["seconds"][i], table.stats["done"][i] = r.seconds, True


@dataclass
class CellJob:
    """Everything :func:`trace_cell` needs for one incident cell but the tracer (which lives where it runs)."""

    incident: Partition
    outgoing: Partition
    cell: int
    rays: int
    max_bounces: int
    rng: np.random.SeedSequence
    margin: float
    optics: Optics
    target_error: float | None
    max_rays: int
    sampler: str
    relative: bool

    def run(self, tracer: Tracer, stop: threading.Event | None = None, map: Callable = map) -> CellResult:
        return trace_cell(
            tracer,
            self.incident,
            self.outgoing,
            self.cell,
            self.rays,
            self.max_bounces,
            self.rng,
            stop,
            self.margin,
            self.optics,
            self.target_error,
            self.max_rays,
            self.sampler,
            self.relative,
            map,
        )


class Run:
    """One scene being simulated into one table (and, with ``output``, one file).

    Everything that can be refused is refused here, before a ray is traced or
    a file is created: the output (:func:`_check_output`), the surface (built
    once; the tracer is built from it only when this process traces).
    """

    def __init__(self, scene: Scene, output=None, resume: bool = False, overwrite: bool = False):
        check_memory(scene)
        sim = scene.simulation
        self.scene = scene
        self.incident, self.outgoing = scene.incident_partition(), scene.receiver_partition()
        self.optics = Optics.from_effects(scene.effects)
        self.table = table = BRDFTable.empty(
            self.incident,
            self.outgoing,
            self.optics.channels,
            sim["max_bounces"],
            scene.to_toml(),
            self.optics.transmission,
        )
        table.symmetry = scene.effects["symmetry"]
        if resume and output is None:
            raise GonioError("resume needs the output file of the interrupted run")
        self.output = None if output is None else Path(output)
        if self.output is not None:
            _check_output(self.output, scene, resume, overwrite)
        self.heightfield = scene.heightfield()
        table.plan = make_plan(scene, BATCH, self.heightfield).to_json()
        self.resume, self.writer = resume, None
        self.streams = np.random.SeedSequence(sim["seed"]).spawn(self.incident.n)

    def open(self) -> None:
        """Create (or reopen, to resume) the partial file and read back its finished cells."""
        if self.output is not None:
            self.writer = _open_writer(self.output, self.table, self.resume)
            if self.resume:
                for i in np.flatnonzero(self.writer.done()):
                    self.writer.read_cell(self.table, int(i))

    def todo(self) -> list[CellJob]:
        """The cells still to trace, as jobs."""
        wanted = self.scene.incident_cells()
        return [self.job(int(i)) for i in wanted[~self.table.stats["done"][wanted]]]

    def job(self, i: int) -> CellJob:
        sim = self.scene.simulation
        return CellJob(
            self.incident,
            self.outgoing,
            i,
            sim["rays_per_cell"],
            sim["max_bounces"],
            self.streams[i],
            self.scene.surface.get("margin", FINITE_MARGIN),
            self.optics,
            sim.get("target_error"),
            ray_cap(sim),
            sim["sampler"],
            self.scene.effects["symmetry"] == "isotropic",
        )

    def store(self, result: CellResult) -> None:
        """Keep a finished cell, and write it to the file at once (the checkpoint)."""
        _store(self.table, result)
        if self.writer is not None:
            self.writer.write_cell(self.table, result.cell)

    def finish(self) -> None:
        self.table.complete = True
        if self.writer is not None:
            self.writer.finish()

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


def simulate(
    scene: Scene,
    progress: bool = False,
    output: Path | str | None = None,
    resume: bool = False,
    overwrite: bool = False,
    scheduler: str | None = None,
) -> BRDFTable:
    """Run the virtual gonioreflectometer on a scene.

    Parameters
    ----------
    scene : Scene
    progress : bool
        Show a progress bar over incident cells on stderr.
    output : path, optional
        Write the table here as cells finish (via ``OUTPUT.partial``, renamed
        when complete). An existing ``output`` is refused unless ``overwrite``.
    resume : bool
        Continue an interrupted run from ``OUTPUT.partial``; its scene must
        match (the thread count may differ).
    scheduler : str, optional
        Trace the cells as tasks on Dask (:mod:`gonio.cluster`): ``"local:N"``
        or a scheduler address ``"tcp://HOST:PORT"``. Default: threads here.

    Returns
    -------
    BRDFTable
        With ``[incident] theta`` only the cells in the range are simulated;
        the others stay not done (``/stats/done``) and look up as nan.
        The table does not depend on threads or scheduler.
    """
    return simulate_many([scene], [output], progress, resume, overwrite, scheduler)[0]


def simulate_many(
    scenes: list[Scene],
    outputs: list,
    progress: bool = False,
    resume: bool | list[bool] = False,
    overwrite: bool = False,
    scheduler: str | None = None,
) -> list[BRDFTable]:
    """:func:`simulate` for several scenes at once, their cells fanned out over one executor.

    ``resume``: for every scene, or a list with one flag per scene. Each
    table is finished (written to its final name) as soon as its last cell
    is in, so an interruption keeps every finished table.
    """
    if not scenes:
        return []
    resumes = resume if isinstance(resume, list) else [resume] * len(scenes)
    if len(scenes) > 1:
        check_memory(scenes)  # together; each Run checks its own scene alone
    runs = [Run(*args, overwrite) for args in zip(scenes, outputs, resumes, strict=True)]
    if scheduler is not None:
        from . import cluster

        client = cluster.connect(scheduler)  # refused before any file is written
    try:
        for run in runs:
            run.open()
        jobs = [(r, job) for r, run in enumerate(runs) for job in run.todo()]
        total = sum(len(run.scene.incident_cells()) for run in runs)
        bar = tqdm(
            total=total,
            initial=total - len(jobs),
            unit="cell",
            disable=not progress,
            desc="incident cells",
            leave=False,
        )
        left = Counter(r for r, _ in jobs)  # cells still to come, per run
        for r in [r for r in range(len(runs)) if left[r] == 0]:
            runs[r].finish()  # resumed with every cell done
        stop = threading.Event()
        with bar, _sigint_sets(stop):
            if scheduler is None:
                threads = resolve_threads(scenes[0].simulation["threads"])
                results = _on_threads(runs, jobs, threads, stop)
            else:
                results = cluster.on_dask(runs, jobs, client, stop)
            for r, result in results:
                runs[r].store(result)
                left[r] -= 1
                if left[r] == 0:
                    runs[r].finish()
                bar.update()
                if stop.is_set():
                    raise KeyboardInterrupt
    finally:
        for run in runs:
            run.close()
        if scheduler is not None:
            cluster.disconnect(client)
    return [run.table for run in runs]


@contextmanager
def _sigint_sets(stop: threading.Event):
    """While running, Ctrl-C sets ``stop`` rather than raising wherever the main thread is.

    A KeyboardInterrupt raised inside a weakref or GC callback is printed and
    lost, and the run would go on; instead the cells in flight end at their
    next batch and the run raises KeyboardInterrupt where it stores results.
    A second Ctrl-C raises at once.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        if stop.is_set():
            raise KeyboardInterrupt
        stop.set()

    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _on_threads(runs: list[Run], jobs: list[tuple[int, CellJob]], threads: int, stop: threading.Event):
    """Yield ``(run, CellResult)`` as cells finish, traced on ``threads`` threads here.

    All tracing happens in one pool of ``threads`` workers, fed the batches of
    the cells in flight (so one big cell uses every core too); another pool
    holds the cells in flight. Once ``stop`` is set the cells in flight end
    at their next batch and this raises KeyboardInterrupt.
    """
    pending = Counter(r for r, _ in jobs)
    tracers, lock = {}, threading.Lock()

    def tracer(r: int) -> Tracer:  # built by the first cell of a run that needs it, dropped after its last
        with lock:
            if r not in tracers:
                tracers[r] = Tracer(build_tile(runs[r].heightfield))
            return tracers[r]

    with ThreadPoolExecutor(threads) as batches, ThreadPoolExecutor(threads + 1) as cells:
        futures = {cells.submit(lambda r=r, job=job: job.run(tracer(r), stop, batches.map)): r for r, job in jobs}
        try:
            for future in as_completed(futures):
                r = futures[future]
                try:
                    result = future.result()
                except Cancelled:
                    raise KeyboardInterrupt from None
                yield r, result
                pending[r] -= 1
                if pending[r] == 0:
                    with lock:
                        tracers.pop(r, None)
        except BaseException:
            stop.set()  # cells in flight end at their next batch
            cells.shutdown(wait=False, cancel_futures=True)
            batches.shutdown(wait=False, cancel_futures=True)
            raise


def calibrate(scene: Scene, rays: int = 50_000) -> dict:
    """Time the scene on this machine: build its mesh, trace its most normal and most grazing cell on one thread.

    Returns rays, seconds, rays_per_second, segments_per_ray and setup_seconds
    (mesh and Embree scene), for :meth:`gonio.plan.Plan.calibrated`.
    """
    began = time.perf_counter()
    tracer = Tracer(build_tile(scene.heightfield()))
    setup = time.perf_counter() - began
    incident, outgoing = scene.incident_partition(), scene.receiver_partition()
    optics = Optics.from_effects(scene.effects)
    rays = min(rays, scene.simulation["rays_per_cell"])
    wanted = scene.incident_cells()
    theta = incident.theta_center[wanted]
    cells = sorted({int(wanted[np.argmin(theta)]), int(wanted[np.argmax(theta)])})
    margin, bounces = scene.surface.get("margin", FINITE_MARGIN), scene.simulation["max_bounces"]
    rng = np.random.default_rng(0)
    began = time.perf_counter()
    segments = sum(
        trace_cell(tracer, incident, outgoing, c, rays, bounces, rng, None, margin, optics).segments for c in cells
    )
    seconds = time.perf_counter() - began
    traced = rays * len(cells)
    return {
        "rays": traced,
        "seconds": seconds,
        "rays_per_second": traced / seconds,
        "segments_per_ray": segments / traced,
        "setup_seconds": setup,
    }


def written_for(table: BRDFTable, scene: Scene) -> bool:
    """Whether ``table`` was simulated from ``scene`` (up to what cannot change results: threads)."""
    return Scene.from_toml_text(table.scene).physics_key() == scene.physics_key()


def _check_output(output: Path, scene: Scene, resume: bool, overwrite: bool) -> None:
    """Refuse, before anything is traced or written, what would lose or mix up results."""
    tmp = partial_path(output)
    if output.exists() and not overwrite:
        raise GonioError(f"output {str(output)!r} exists; pass --overwrite to replace it")
    if resume:
        if not tmp.exists():
            raise GonioError(f"nothing to resume: {str(tmp)!r} does not exist")
        if not written_for(BRDFTable.load(tmp), scene):
            raise GonioError(f"{str(tmp)!r} was written for a different scene; resume needs the same scene")
    elif tmp.exists() and not overwrite:
        raise GonioError(
            f"{str(tmp)!r} holds an interrupted run; pass --resume to continue it or --overwrite to start again"
        )


def _open_writer(output: Path, table: BRDFTable, resume: bool) -> TableWriter:
    try:
        return TableWriter(output, table, resume=resume)
    except OSError as err:
        raise GonioError(f"cannot write {str(partial_path(output))!r}: {err}") from None
