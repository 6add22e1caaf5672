"""A scene simulated into a table: its units on threads or Dask, realisations added up, checkpoint, Ctrl-C.

The unit of work is one incident cell on one realisation of the surface
(:class:`gonio.simulate.CellJob`). Units go out realisation by realisation,
so the meshes alive at once are those of the one or two realisations in
flight, never all of them. A cell's realisations are added in realisation
order whatever order they finish in, so a table is the same, bit for bit, on
any number of threads, on Dask, and after a resume.

Checkpoint: a run writes ``NAME.partial`` as it goes (:class:`gonio.checkpoint.TableWriter`).
A finished cell is written, flushed, then marked done; with realisations,
a cell still waiting for some has the sum of those it has
(:class:`gonio.estimate.Moments`) written to one of two slots, and only
then its count of realisations, so a kill at any instant leaves either the
old sum or the new one.

Incident cells run in parallel threads (Embree and numpy release the GIL);
each has its own random stream spawned from the scene seed, and each of
its realisations and batches a stream keyed by position under it
(:func:`gonio.rays.child`), so results do not depend on the thread count or on
the order in which units finish.
"""

from __future__ import annotations

import ctypes
import math
import signal
import threading
import time
import warnings
from collections import Counter
from concurrent.futures import ThreadPoolExecutor, as_completed
from contextlib import contextmanager
from pathlib import Path

import numpy as np
from tqdm import tqdm

from .checkpoint import partial_path
from .effects import Optics
from .errors import GonioError, GonioWarning, Interrupted
from .estimate import Moments
from .mesh import build_tile
from .output import check_output, open_writer
from .plan import check_memory, make_plan
from .pooling import images_of, pool
from .rays import child
from .realisations import Pieces
from .scene import Scene
from .schema import FINITE_MARGIN, ray_cap
from .simulate import BATCH, Cancelled, CellJob, CellResult, calibrate
from .table import BRDFTable
from .threads import resolve_threads
from .tracer import Tracer

_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # glibc's mallopt parameters (malloc.h)


class SurfaceWarning(GonioWarning):
    """A surface that cannot be what its scene asks for (:func:`gonio.realisations.surface_warnings`)."""


def reuse_freed_memory() -> None:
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
    threads). Called when a run starts, not on import. Without glibc's
    ``mallopt`` (macOS, Windows) this does nothing.
    """
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (AttributeError, OSError, TypeError):
        return
    mallopt(_M_MMAP_THRESHOLD, 32 << 20)
    mallopt(_M_TRIM_THRESHOLD, 64 << 20)


class Run:
    """One scene being simulated into one table (and, with ``output``, one file).

    Everything that can be refused is refused here, before a file is created
    and (but for the calibration of ``realisations = "auto"``) before a ray
    is traced: the output (:func:`gonio.output.check_output`), the memory,
    the surface (its realisation 0 is built once; the tracer is built from
    it only when this process traces). What is wrong with the surface is
    said by :meth:`warn`, once the run goes ahead.
    """

    def __init__(self, scene: Scene, output=None, resume: bool = False, overwrite: bool = False):
        if resume and output is None:
            raise GonioError("resume needs the output file of the interrupted run")
        self.output = None if output is None else Path(output)
        if self.output is not None:
            check_output(self.output, scene, resume, overwrite)
        scene, split = resolved(scene, partial_path(self.output) if resume else None)
        check_memory(scene)
        sim = scene.simulation
        self.scene = scene
        self.heightfield = scene.heightfield()
        self.incident, self.outgoing = scene.incident_partition(), scene.receiver_partition(self.heightfield)
        self.optics = Optics.from_effects(scene.effects)
        self.realisations = int(scene.surface.get("realisations", 1))
        self.table = table = BRDFTable.empty(
            self.incident,
            self.outgoing,
            self.optics.channels,
            sim["max_bounces"],
            scene.to_toml(),
            self.optics.transmission,
            scene.effects.get("brdf_by_order", False),
        )
        table.symmetry, table.target_split = scene.effects["symmetry"], split
        bins = self.outgoing.n * len(self.optics.channels) * (2 if self.optics.transmission else 1)
        self.pieces = Pieces.of(scene.surface, self.heightfield, bins)
        self.images = images_of(scene.surface, scene.effects, self.incident, self.outgoing, self.heightfield.periodic)
        if sim.get("target_error_kind") == "surface" and not self.pieces.estimable:
            raise GonioError(
                f"target_error_kind = 'surface' needs a surface error, and this surface has none: "
                f"{self.pieces.describe()}"
            )
        plan = make_plan(scene, BATCH, self.heightfield, self.pieces)
        table.plan, table.warnings, table.surface_error = plan.to_json(), plan.warnings, self.pieces.to_dict()
        self.resume, self.writer = resume, None
        self.streams = np.random.SeedSequence(sim["seed"]).spawn(self.incident.n)
        self.folded = np.zeros(self.incident.n, np.int64)  # realisations added into each cell's sum
        self.sums: dict[int, Moments] = {}  # cells with some realisations added, not all
        self.waiting: dict[int, dict[int, CellResult]] = {}  # units that finished before an earlier realisation

    def warn(self) -> None:
        """Give the surface's warnings (:class:`SurfaceWarning`, one line each on the command line)."""
        for text in self.table.warnings:
            warnings.warn(text, SurfaceWarning, stacklevel=2)

    def surface(self, realisation: int):
        """The heightfield of a realisation (realisation 0 is kept)."""
        return self.heightfield if realisation == 0 else self.scene.heightfield(realisation)

    def open(self) -> None:
        """Create (or reopen, to resume) the partial file and read back its finished cells and sums."""
        if self.output is None:
            return
        template = self.job(0).tally().moments() if self.realisations > 1 else None
        self.writer = open_writer(self.output, self.table, self.resume, template)
        if not self.resume:
            return
        for i in np.flatnonzero(self.writer.done()):
            self.writer.read_cell(self.table, int(i))
        if template is not None:
            self.folded[:] = np.where(self.table.stats["done"], self.realisations, self.writer.folded())
            for i in np.flatnonzero((self.folded > 0) & ~self.table.stats["done"]):
                self.sums[int(i)] = self.writer.read_moments(int(i))

    def todo(self) -> list[CellJob]:
        """The units still to trace, realisation by realisation."""
        wanted = self.scene.incident_cells()
        left = wanted[~self.table.stats["done"][wanted]]
        return [self.job(int(i), r) for r in range(self.realisations) for i in left if r >= self.folded[i]]

    def job(self, i: int, realisation: int = 0) -> CellJob:
        """Incident cell ``i`` on ``realisation``: its share of the rays, its stream and its target."""
        sim, N = self.scene.simulation, self.realisations
        target = sim.get("target_error")
        return CellJob(
            self.incident,
            self.outgoing.cells(i),
            i,
            _share(sim["rays_per_cell"], N, realisation),
            sim["max_bounces"],
            child(self.streams[i], realisation),
            self.scene.surface.get("margin", FINITE_MARGIN),
            self.optics,
            None if target is None else target * math.sqrt(N),  # the mean of N realisations has 1/sqrt(N) of it
            _share(ray_cap(sim), N, realisation),
            sim["sampler"],
            self.scene.effects["symmetry"] == "isotropic",
            self.pieces,
            realisation,
            sim.get("target_error_kind", "mc"),
            self.scene.effects.get("brdf_by_order", False),
        )

    def add(self, result: CellResult) -> bool:
        """Add a finished unit into its cell, in realisation order; True when that finished the cell.

        A finished cell is stored and written to the file at once (the
        checkpoint); a cell still waiting for realisations has its sum written.
        """
        i = result.cell
        self.waiting.setdefault(i, {})[result.realisation] = result
        finished = False
        while self.folded[i] in self.waiting[i]:
            unit = self.waiting[i].pop(int(self.folded[i]))
            self.sums[i] = unit.moments if i not in self.sums else self.sums[i] + unit.moments
            self.folded[i] += 1
            if self.folded[i] == self.realisations:
                moments = self.sums.pop(i)
                P = self.outgoing.cells(i).projected_solid_angle
                self.table.store(i, moments.estimate(P, self.pieces.estimator), moments)
                if self.writer is not None:
                    self.writer.write_cell(self.table, i)
                finished = True
            elif self.writer is not None:
                self.writer.write_moments(i, int(self.folded[i]), self.sums[i])
        return finished

    def finish(self) -> None:
        """Pool the table over the material's symmetries (:mod:`gonio.pooling`), then write it to its name."""
        self.table.complete = True
        if self.images is not None:
            pool(self.table, self.images, self.pieces.estimator)
        if self.writer is not None:
            self.writer.finish(pooled=self.table if self.images is not None else None)

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


def resolved(scene: Scene, resume_from: Path | None = None) -> tuple[Scene, dict]:
    """``scene`` with ``surface.realisations = "auto"`` worked out, and how (:attr:`BRDFTable.target_split`).

    Any other scene comes back as it is, with {}. The target is the surface
    error of the worst lobe bin of the (pooled) table. A calibration on one
    surface (:func:`gonio.simulate.calibrate`, :func:`realisation_seconds`)
    measures each lobe bin's surface and Monte Carlo parts and what a
    realisation costs; :meth:`gonio.plan.Plan.split` finds the cheapest
    realisations N and rays per realisation R that bring every bin to the
    target, with at most ``max_rays_per_cell`` rays per cell in all. The run
    is then :meth:`Scene.resolved`: N x R rays per cell, with no unit
    stopping on its own error. Timings differ between runs, so a resumed run
    (``resume_from``: its partial file) takes N and R from there.
    """
    if scene.surface.get("realisations") != "auto":
        return scene, {}
    if resume_from is not None and (kept := BRDFTable.load(resume_from).target_split):
        return scene.resolved(kept["realisations"], kept["rays_per_realisation"]), kept
    split, _ = work_out(scene)
    return scene.resolved(split["realisations"], split["rays_per_realisation"]), split


def work_out(scene: Scene) -> tuple[dict, dict]:
    """The split of :func:`resolved` for an ``"auto"`` scene, freshly calibrated; and the calibration."""
    sim = scene.simulation
    probe = scene.resolved(1, sim["rays_per_cell"])  # one surface: what the calibration measures
    check_memory(probe)  # before the calibration builds it
    calibration = calibrate(probe)
    if calibration["bin_parts"] is None:
        raise GonioError(
            "surface.realisations = 'auto' measures the surface error on one surface, and it has none: "
            f"{Pieces.of(probe.surface, probe.heightfield(), 1).describe()}; give a number of realisations"
        )
    calibration["realisation_seconds"] = realisation_seconds(probe)
    split = make_plan(probe, BATCH).calibrated(calibration).split(sim["target_error"], ray_cap(sim))
    timing = {k: calibration[k] for k in ("rays", "seconds", "rays_per_second", "realisation_seconds")}
    return {"target": sim["target_error"], **split, "calibration": timing, "scene": scene.to_toml()}, calibration


def realisation_seconds(scene: Scene, realisations: int = 4, rays: int = 64) -> float:
    """Wall time one realisation of ``scene`` costs apart from its rays, on the scene's threads.

    The scene run on ``realisations`` surfaces of ``rays`` rays per cell each
    (after one such run, which loads what a first run loads): its surfaces,
    meshes and Embree scenes, its units and their sums, the table; over
    ``realisations``. For :meth:`gonio.plan.Plan.calibrated`, whose advice
    may trade rays for realisations.
    """
    raw = scene.to_dict()
    raw["surface"]["realisations"] = realisations
    raw["simulation"] |= {
        "rays_per_cell": rays * realisations,
        "target_error": None,
        "target_error_kind": None,
        "max_rays_per_cell": None,
    }
    raw["simulation"] = {k: v for k, v in raw["simulation"].items() if v is not None}
    small = Scene.from_dict(raw)
    simulate(small)
    began = time.perf_counter()
    simulate(small)
    return (time.perf_counter() - began) / realisations


def _share(rays: int, realisations: int, k: int) -> int:
    """Realisation ``k``'s share of ``rays``: as equal as integers allow, the first ones one more."""
    return rays // realisations + (k < rays % realisations)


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
        Show a progress bar over incident cells (times realisations) on stderr.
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
    reuse_freed_memory()
    resumes = resume if isinstance(resume, list) else [resume] * len(scenes)
    if len(scenes) > 1:
        check_memory(scenes)  # together ("auto" as one realisation); each Run checks its own scene alone
    runs = [Run(*args, overwrite) for args in zip(scenes, outputs, resumes, strict=True)]
    if scheduler is not None:
        from . import cluster

        client = cluster.connect(scheduler)  # refused before any file is written
    try:
        for run in runs:
            run.open()
        for run in runs:
            run.warn()
        jobs = [(r, job) for r, run in enumerate(runs) for job in run.todo()]
        total = sum(len(run.scene.incident_cells()) * run.realisations for run in runs)
        several = any(run.realisations > 1 for run in runs)
        bar = tqdm(
            total=total,
            initial=total - len(jobs),
            unit="cell",
            disable=not progress,
            desc="incident cells x realisations" if several else "incident cells",
            leave=False,
        )
        left = Counter(r for r, _ in jobs)  # units still to come, per run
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
                runs[r].add(result)
                left[r] -= 1
                if left[r] == 0:
                    runs[r].finish()
                bar.update()
                if stop.is_set():
                    raise Interrupted.of(stop)
    finally:
        for run in runs:
            run.close()
        if scheduler is not None:
            cluster.disconnect(client)
    return [run.table for run in runs]


STOPPING = (signal.SIGINT, signal.SIGTERM)  # Ctrl-C, and what batch schedulers send before SIGKILL


@contextmanager
def _sigint_sets(stop: threading.Event):
    """While running, Ctrl-C (or SIGTERM) sets ``stop`` rather than raising wherever the main thread is.

    A KeyboardInterrupt raised inside a weakref or GC callback is printed and
    lost, and the run would go on; instead the cells in flight end at their
    next batch and the run raises :class:`Interrupted` where it stores
    results, naming the signal (:meth:`Interrupted.of`). A second signal
    raises at once.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        if stop.is_set():
            raise Interrupted(signum)
        stop.signum = signum
        stop.set()

    previous = {s: signal.signal(s, handler) for s in STOPPING}
    try:
        yield
    finally:
        for s, old in previous.items():
            signal.signal(s, old)


def _on_threads(runs: list[Run], jobs: list[tuple[int, CellJob]], threads: int, stop: threading.Event):
    """Yield ``(run, CellResult)`` as units finish, traced on ``threads`` threads here.

    All tracing happens in one pool of ``threads`` workers, fed the batches of
    the units in flight (so one big cell uses every core too); another pool
    holds the units in flight. A realisation's tracer is built by its first
    unit and dropped after its last. Once ``stop`` is set the units in flight
    end at their next batch and this raises KeyboardInterrupt.
    """
    pending = Counter((r, job.realisation) for r, job in jobs)
    tracers, lock = {}, threading.Lock()  # (run, realisation) -> [its own lock, its tracer once built]

    def tracer(key: tuple[int, int]) -> Tracer:
        with lock:
            entry = tracers.setdefault(key, [threading.Lock(), None])
        with entry[0]:  # one build per surface; units of other surfaces need not wait for it
            if entry[1] is None:
                r, realisation = key
                entry[1] = Tracer(build_tile(runs[r].surface(realisation)))
            return entry[1]

    with ThreadPoolExecutor(threads) as batches, ThreadPoolExecutor(threads + 1) as units:
        futures = {
            units.submit(lambda r=r, job=job: job.run(tracer((r, job.realisation)), stop, batches.map)): (r, job)
            for r, job in jobs
        }
        try:
            for future in as_completed(futures):
                r, job = futures[future]
                try:
                    result = future.result()
                except Cancelled:
                    raise Interrupted.of(stop) from None
                yield r, result
                key = (r, job.realisation)
                pending[key] -= 1
                if pending[key] == 0:
                    with lock:
                        tracers.pop(key, None)
        except BaseException:
            stop.set()  # units in flight end at their next batch
            units.shutdown(wait=False, cancel_futures=True)
            batches.shutdown(wait=False, cancel_futures=True)
            raise
