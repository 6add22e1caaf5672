"""What a run will do, before anything is traced: the stages on and off, the budget, memory and time.

The stages, ray budget and memory follow from the scene alone
(:func:`make_plan`); every table stores them (root attribute ``plan``,
JSON). A time estimate needs a short calibration on this machine
(:func:`gonio.simulate.calibrate`: build the mesh, trace the most normal and
the most grazing incident cell on one thread), scaled by
:meth:`Plan.calibrated` to the whole run assuming linear scaling over the
threads.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass, field

import numpy as np

from .binning import KLEMS_BASES
from .effects import Optics
from .errors import GonioError
from .estimate import GROUPS, ORDERS
from .heightfield import Heightfield
from .pooling import POOLED_SCHEMES, images_of
from .realisations import BLOCK_BUDGET, MAX_BLOCKS, Pieces, surface_warnings
from .scene import Scene
from .schema import ray_cap
from .threads import resolve_threads

BYTES_PER_FACET = 230  # mesh, facet planes, Embree's copy and BVH: peak RSS of a 4096^2 run over its 33.5 M facets
BYTES_PER_SAMPLE = 96  # making a heightfield: the height and the FFT arrays of the Gaussian generator


def _cells(section) -> int:
    """Cells of a partition section, without building it."""
    if section["scheme"] == "directions":
        return len(section["directions"])
    res = section["resolution"]
    if section["scheme"] == "klems":
        return sum(KLEMS_BASES[res][1])
    return int(res) ** 2 if section["scheme"] == "shirley-chiu" else int(np.prod(res))


def realisations(scene: Scene) -> int:
    """The scene's number of realisations; 1 for "auto" until the run works it out (:func:`gonio.run.resolved`)."""
    N = scene.surface.get("realisations", 1)
    return 1 if N == "auto" else int(N)


def meshes_in_flight(scene: Scene) -> int:
    """Realisations whose meshes can be alive at once: those the units in flight (threads + 1) span."""
    cells = len(scene.incident["directions"]) if scene.incident["scheme"] == "directions" else _cells(scene.incident)
    threads = resolve_threads(scene.simulation["threads"])
    return min(realisations(scene), 1 + math.ceil(threads / max(cells, 1)))


def memory_needed(scene: Scene) -> dict:
    """Bytes the run will hold at its peak, from the scene's keys alone (nothing is built).

    A surface read from a file (``image``, ``file``) is counted when read; its
    grid is not known before. With realisations, only the meshes in flight
    (:func:`meshes_in_flight`) are counted, and the sums of the cells waiting
    for their other realisations.
    """
    n_in, n_out = _cells(scene.incident), _cells(scene.receiver)
    C = len(Optics.from_effects(scene.effects).channels)
    res = scene.surface.get("resolution")
    samples = 0 if res is None else int(np.prod(res)) if isinstance(res, (list, tuple)) else int(res) ** 2
    bins = (2 if scene.effects["transmission"] else 1) * n_out * C  # BRDF (and BTDF) bins of one cell
    threads = resolve_threads(scene.simulation["threads"])
    copies = 1 + (ORDERS if scene.effects.get("brdf_by_order") else 0)  # the bins again by order
    tally = 8 * min(BLOCK_BUDGET, MAX_BLOCKS**2 * bins) * copies  # the sums per piece of one batch of rays
    sums = 8 * n_in * (4 * bins + GROUPS * n_out * C) * copies if realisations(scene) > 1 else 0
    table = (8 * 3 * n_in * bins + 4 * GROUPS * n_in * n_out * C) * copies + 8 * 16 * (n_in + n_out)
    return {
        "surface": BYTES_PER_SAMPLE * samples,
        "mesh": BYTES_PER_FACET * 2 * samples * meshes_in_flight(scene),
        "table": table + sums,
        "tallies": tally * (3 * threads + 1),
    }


def proc_bytes(path: str, key: str) -> int | None:
    """A ``key: N kB`` line of a Linux /proc file (``/proc/meminfo``, ``/proc/self/status``) in bytes, or None."""
    try:
        with open(path) as f:
            for line in f:
                if line.startswith(key + ":"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def available_memory() -> int:
    """Bytes this machine can give a new allocation now (``MemAvailable``), or its physical memory."""
    available = proc_bytes("/proc/meminfo", "MemAvailable")
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") if available is None else available


def sweep_memory_needed(scenes: list[Scene]) -> dict:
    """Bytes at the peak of several scenes run together (a sweep), from their keys alone.

    Every table is held until the end, and so is every heightfield (8 bytes a
    sample, checked and built before anything is traced); one surface is
    made at a time; and the cells in flight may span two runs, so the two
    largest meshes can be alive at once.
    """
    needs = [memory_needed(s) for s in scenes]
    surfaces = [n["surface"] for n in needs]
    return {
        "surface": max(surfaces) + sum(surfaces) * 8 // BYTES_PER_SAMPLE,
        "mesh": sum(sorted((n["mesh"] for n in needs), reverse=True)[:2]),
        "table": sum(n["table"] for n in needs),
        "tallies": max(n["tallies"] for n in needs),
    }


def check_memory(scene: Scene | list[Scene], available: int | None = None) -> None:
    """Refuse, before allocating, a scene (or scenes run together) that would not fit in memory.

    One line with the estimate; a single scene is :func:`memory_needed`, several :func:`sweep_memory_needed`.
    """
    scenes = scene if isinstance(scene, list) else [scene]
    several = len(scenes) > 1
    need = sweep_memory_needed(scenes) if several else memory_needed(scenes[0])
    total, available = sum(need.values()), available_memory() if available is None else available
    if total > available:
        parts = ", ".join(f"{k} {v / 2**30:.1f} GiB" for k, v in need.items() if v >= 0.01 * total)
        what = f"{len(scenes)} scenes run together need" if several else "scene needs"
        raise GonioError(
            f"{what} about {total / 2**30:.1f} GiB ({parts}), more than the {available / 2**30:.1f} GiB "
            "available; lower surface.resolution, receiver.resolution or incident.resolution"
            + (", or sweep fewer points at a time" if several else "")
        )


@dataclass(frozen=True)
class Stage:
    name: str
    on: bool
    detail: str


@dataclass
class Plan:
    """The stages of a run, its budget in rays, its memory in bytes, and (calibrated) its time in seconds."""

    stages: list[Stage]
    incident_cells: int  # simulated ones
    outgoing_cells: int
    channels: int
    facets: int
    rays: tuple[int, int]  # fewest and most primary rays of the run (equal without target_error)
    memory: dict
    threads: int
    realisations: int = 1
    target: dict | None = None  # target_error and its kind, when the run aims at one
    surface: dict = field(default_factory=dict)  # Pieces.to_dict(): where the surface error comes from
    warnings: list = field(default_factory=list)  # realisations.surface_warnings
    calibration: dict | None = None
    seconds: tuple[float, float] | None = None
    advice: list = field(default_factory=list)  # what would reach a surface-error target that rays cannot

    def calibrated(self, calibration: dict) -> Plan:
        """With the time of the run estimated from a calibration (:func:`gonio.simulate.calibrate`).

        Every realisation pays the setup (surface, mesh, Embree scene) once.
        With a surface-error target, also what would reach it if more rays
        cannot (:attr:`advice`).
        """
        self.calibration = calibration
        self.seconds = tuple(self._seconds(rays, self.realisations) for rays in self.rays)
        self.advice = self._advice()
        return self

    def _seconds(self, rays: int, realisations: int, area: float = 1.0) -> float:
        """Time of ``rays`` primary rays on ``realisations`` surfaces of ``area`` times this one's, calibrated.

        Each realisation pays the setup of its surface, and each unit (an
        incident cell on a realisation) its own cost apart from its rays.
        """
        c = self.calibration
        tracing = rays / (c["rays_per_second"] * self.threads)
        if "realisation_seconds" in c:  # measured whole (gonio.run.realisation_seconds)
            return realisations * area * c["realisation_seconds"] + tracing
        units = realisations * self.incident_cells * c.get("unit_seconds", 0.0) / self.threads
        return realisations * area * c["setup_seconds"] + units + tracing

    def _advice(self) -> list[str]:
        """With a surface-error target: whether rays can reach it, and if not, what would (with its time).

        The calibration's two cells tell, per lobe bin, the surface part of
        the error one realisation leaves and the Monte Carlo part at the
        calibration's rays; both are those of the pooled table where the
        scene pools (:func:`gonio.simulate.calibrate`). :meth:`split` finds
        the cheapest realisations and rays that bring every bin to the
        target. A longer period at the same sampling lowers the surface part
        as more realisations do.
        """
        c, t = self.calibration, self.target
        if t is None or t["kind"] != "surface" or not c.get("surface_floor"):
            return []
        target, N = t["value"], self.realisations
        worst = int(np.argmax(c["surface_floor"]))  # the calibration cell with the largest surface part
        a = c["surface_floor"][worst]  # one realisation's surface part
        floor = a / math.sqrt(N)
        if floor <= target:
            return [f"target {target:.2%} (surface error): reachable; the surface part is about {floor:.2%}"]
        split = self.split(target)
        rays, need = split["rays_per_realisation"], split["realisations"]
        total = rays * self.incident_cells * need
        factor = need / N
        res = self.surface.get("resolution")
        grow = math.sqrt(factor)
        return [
            f"target {target:.2%} (surface error): more rays cannot reach it; the surface part alone is about "
            f"{floor:.2%} with {N} realisation{'s' if N > 1 else ''}",
            f"  surface.realisations = {need} with rays_per_cell = {rays * need:,} ({rays:,} per realisation, "
            f"the cheapest split) would (about {self._seconds(total, need):,.0f} s); "
            "surface.realisations = 'auto' works it out at the start of the run",
            f"  or a period {grow:.2f} x as long at the same sampling (surface.size x {grow:.2f}"
            + (f", surface.resolution {res} -> {math.ceil(res * grow)}" if isinstance(res, int) else "")
            + f") with {N} realisation{'s' if N > 1 else ''} (about {self._seconds(total, N, factor):,.0f} s)",
        ]

    def split(self, target: float, cap: int | None = None) -> dict:
        """The cheapest (rays per cell per realisation R, realisations N) that bring every lobe bin to ``target``.

        Bin j of the calibration has relative surface part a_j (one
        realisation) and Monte Carlo part m_j at the calibration's rays r;
        N realisations of R rays give it ``sqrt((a_j^2 + m_j^2 r / R) / N)``.
        The worst bin of a table is where both are large at once, which a
        calibration of a few cells cannot tell (the largest relative errors
        of a table are in bins of few rays, whose two parts are estimated
        from the same rays): the plan takes the worst of each part as if in
        one bin, an upper bound of the calibration's worst bin (the default
        scene at 2%: 6.35% predicted, 6.23% found at 16 x 9,085 rays; taking
        the worst bin's own sum predicted 5.4%). For each R on a grid, N is
        the least that brings that bound to the target; the time
        ``N (setup + units + R x per-ray cost)`` picks R.

        ``cap``: at most this many rays per cell in all (N R); when no split
        within it reaches the target, the one that comes nearest. Returns
        ``rays_per_realisation``, ``realisations``, ``expected_error`` (the
        bound), ``seconds`` and ``reached`` (whether the bound is the target).
        """
        c = self.calibration
        a, m = (np.asarray(v, float) for v in c["bin_parts"])
        a2, m2 = float(np.max(a * a)), float(np.max(m * m))  # the worst of each part, as if in one bin
        r = c.get("rays_per_cell", c["rays"] / max(len(c["cells"]), 1))
        best = None
        grid = np.unique(np.geomspace(1000, 1e8, 121).astype(np.int64))
        for R in grid if cap is None or cap >= grid[0] else [cap]:
            N = max(1, math.ceil((a2 + m2 * r / R) / target**2))
            if cap is not None:
                N = min(N, cap // R, 1 << 16)
                if N < 1:
                    break
            error = math.sqrt((a2 + m2 * r / R) / N)
            cost = self._seconds(N * R * self.incident_cells, N)
            key = (error > target * (1 + 1e-9), error if error > target else cost)  # reach it first, then cheapest
            if best is None or key < best[0]:
                best = (key, int(R), N, error, cost)
        _, R, N, error, cost = best
        return {
            "rays_per_realisation": R,
            "realisations": N,
            "expected_error": error,
            "seconds": float(cost),
            "reached": error <= target * (1 + 1e-9),
        }

    def to_dict(self) -> dict:
        return asdict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict())

    def lines(self) -> list[str]:
        """The plan as text, one line each."""
        out = [f"{'on ' if s.on else 'off'}  {s.name:20s} {s.detail}" for s in self.stages]
        lo, hi = self.rays
        rays = f"{lo:,}" if lo == hi else f"{lo:,} to {hi:,}"
        on = f" on {self.realisations} realisations" if self.realisations > 1 else ""
        out.append(f"budget: {rays} primary rays over {self.incident_cells} incident cells{on}")
        mb = {k: v / 2**20 for k, v in self.memory.items()}
        out.append("memory: " + ", ".join(f"{k} {v:,.1f} MiB" for k, v in mb.items()))
        if self.calibration is not None:
            c = self.calibration
            out.append(
                f"calibration: {c['rays']:,} rays in {c['seconds']:.2f} s on one thread "
                f"({c['rays_per_second'] / 1e6:.3f} M rays/s, {c['segments_per_ray']:.2f} segments per ray; "
                f"mesh and Embree scene {c['setup_seconds']:.2f} s)"
            )
            s_lo, s_hi = self.seconds
            when = f"{s_lo:,.1f} s" if lo == hi else f"{s_lo:,.1f} to {s_hi:,.1f} s"
            out.append(f"time: about {when} on {self.threads} threads (linear scaling assumed)")
        out.extend(self.advice)
        out.extend(f"warning: {w}" for w in self.warnings)
        return out


def _unpooled(scene: Scene) -> str:
    """Why a scene's bins are not pooled over images (:mod:`gonio.pooling`)."""
    schemes = {scene.incident["scheme"], scene.receiver["scheme"]} - {*POOLED_SCHEMES, "directions"}
    if scene.effects["pool"] == "none":
        return "off (pool = 'none'): each bin from its own cell pair"
    if scene.surface["generator"] in ("image", "file"):
        return "a measured surface, whose process has no known symmetry: each bin from its own cell pair"
    if schemes:
        return f"{', '.join(sorted(schemes))} cells are not pooled: each bin from its own cell pair"
    return "no symmetry of the surface's process maps these cells onto cells: each bin from its own cell pair"


def _stage(name: str, on: bool, detail_on, detail_off: str) -> Stage:
    """A stage whose detail, when on, is computed (it may need keys that only an enabled stage has)."""
    return Stage(name, bool(on), detail_on() if on else detail_off)


def make_plan(scene: Scene, batch: int, hf: Heightfield | None = None, pieces: Pieces | None = None) -> Plan:
    """The plan of ``scene``, whose rays are traced ``batch`` at a time per thread.

    ``hf``: the scene's heightfield (realisation 0) if already built (it is
    built otherwise); ``pieces``: its pieces, if already known.
    """
    check_memory(scene)
    sim, eff = scene.simulation, scene.effects
    hf = scene.heightfield() if hf is None else hf
    incident, outgoing = scene.incident_partition(), scene.receiver_partition(hf)
    optics = Optics.from_effects(eff)
    C = len(optics.channels)
    ny, nx = hf.shape
    facets = 2 * (nx if hf.periodic else nx - 1) * (ny if hf.periodic else ny - 1)
    rays = sim["rays_per_cell"]
    target = sim.get("target_error")
    cells = len(scene.incident_cells())
    budget = (cells * rays, cells * (ray_cap(sim) if target else rays))
    threads = resolve_threads(sim["threads"])
    N = realisations(scene)
    if pieces is None:
        pieces = Pieces.of(scene.surface, hf, outgoing.n * C * (2 if optics.transmission else 1))
    names = [str(c) for c in optics.channels]
    images = images_of(scene.surface, eff, incident, outgoing, hf.periodic)
    bounces, sobol, iso = sim["max_bounces"], sim["sampler"] == "sobol", eff["symmetry"] == "isotropic"
    kind = sim.get("target_error_kind", "mc")
    of = "surface" if kind == "surface" else "Monte Carlo"
    per_cell = f"{rays:,} rays per round to {target:.2%} {of} error" if target else f"{rays:,} rays per cell"
    periodic = "periodic" if hf.periodic else "finite patch"
    stages = [
        Stage("surface", True, f"{scene.surface['generator']} {nx} x {ny}: {facets:,} facets, {periodic}"),
        Stage("tracing", True, f"{cells} of {incident.n} incident x {outgoing.n} outgoing cells, {per_cell}"),
        _stage(
            "realisations",
            N > 1,
            lambda: (
                f"{N} independent surfaces, {rays // N:,} rays per cell each; "
                f"{meshes_in_flight(scene)} meshes alive at a time"
            ),
            "one surface",
        ),
        Stage("surface error", pieces.estimable and pieces.kind != "deterministic", pieces.describe()),
        _stage(
            "multiple scattering",
            bounces > 1,
            lambda: f"up to {bounces} bounces",
            "single scattering: a ray that meets the surface again is trapped (masking)",
        ),
        _stage(
            "fresnel",
            optics.fresnel is not None,
            lambda: f"{eff['fresnel']} ({eff.get('material') or eff.get('ior')})",
            "F = 1: rays carry no weights",
        ),
        _stage("spectral channels", C > 1, lambda: ", ".join(names), "one achromatic channel"),
        _stage(
            "lambertian facets",
            optics.facet == "lambertian",
            lambda: f"albedo {np.round(optics.albedo, 4).tolist()}",
            "mirror facets",
        ),
        _stage(
            "accuracy target",
            target is not None,
            lambda: f"cap {ray_cap(sim):,} rays per cell",
            "a fixed number of rays per cell",
        ),
        _stage(
            "quasi-Monte Carlo",
            sobol,
            lambda: "16 scrambled Sobol sets, error bars from their spread",
            "independent random rays (directions stratified)",
        ),
        _stage(
            "transmission",
            optics.transmission,
            lambda: f"refraction into index {optics.ior:g}: a BTDF below the surface",
            "reflection only",
        ),
        _stage(
            "isotropic symmetry",
            iso,
            lambda: (
                "one azimuth of incidence, each ray from an azimuth of its own, outgoing azimuth phi_o - phi_i; "
                "the lobe's mirror halves about the plane of incidence folded onto one (a 3-D table)"
                if incident.scheme == "rgl"
                else "rings of incidence, outgoing azimuth phi_o - phi_i (a 3-D table)"
            ),
            "the full 4-D table",
        ),
        _stage(
            "symmetries of the material",
            images is not None,
            lambda: (
                f"{', '.join(images.names)}: each bin from up to {images.size} images of its cell pair; "
                f"surface error from the spread of the {GROUPS} groups of pieces"
            ),
            _unpooled(scene),
        ),
        _stage(
            "rgl layout",
            outgoing.scheme == "rgl",
            lambda: (
                f"per incident node, {outgoing.N} x {outgoing.N} samples warped onto its lobe (Beckmann "
                f"{outgoing.distribution.beckmann.alpha_x:.3f} x {outgoing.distribution.beckmann.alpha_y:.3f} of the "
                "surface's slopes): cells that share the rays alike; exported to .bsdf as it is"
            ),
            "outgoing cells the same for every incident cell",
        ),
    ]
    weights = batch * C * 8 * 3 if optics.weighted else 0
    need = memory_needed(scene)
    memory = {
        "table": need["table"],
        "mesh": BYTES_PER_FACET * facets * meshes_in_flight(scene),
        "rays in flight": threads * (batch * 8 * 16 + weights),
        "tallies": 8 * pieces.per_realisation * outgoing.n * C * (2 if optics.transmission else 1) * (3 * threads + 1),
    }
    surface = pieces.to_dict() | {"resolution": scene.surface.get("resolution")}
    return Plan(
        stages,
        cells,
        outgoing.n,
        C,
        facets,
        budget,
        memory,
        threads,
        realisations=N,
        target=None if target is None else {"value": target, "kind": kind},
        surface=surface,
        warnings=surface_warnings(scene.surface, hf, pieces),
    )
