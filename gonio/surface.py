"""What a surface is made of: height and slope statistics, measured D and G1.

Everything is measured on the triangle mesh the rays see (:mod:`gonio.mesh`),
not on an idealised continuous surface, so that these are the statistics a
simulated BRDF really follows. As vgonio does, the normal distribution is an
area-weighted histogram of facet normals and the masking function is
measured by tracing rays.

Two identities of heightfields (Heitz 2014, §3-4) hold on the mesh to
rounding and make good checks:

- ``int D(wm) cos(theta_m) dwm = 1``: facets project onto the macro-surface
  exactly once;
- ``int G1(wo, wm) <wo.wm> D(wm) dwm = cos(theta_o)``: seen from ``wo``,
  the visible facets project onto exactly the macro-surface's projected
  area. The facet-averaged masking ``G1(wo)`` is therefore
  ``cos(theta_o) / int <wo.wm> D dwm``, which is Smith's G1 of the surface's
  *own* D; how far a Smith-Beckmann G1 strays from it measures how far the
  surface's D strays from Beckmann.

References
----------
- Heitz, E. (2014). Understanding the masking-shadowing function in
  microfacet-based BRDFs. JCGT 3(2).
- Smith, B. (1967). Geometrical shadowing of a random rough surface. IEEE
  Trans. Antennas Propag. 15(5).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass

import numpy as np

from .binning import Partition, ShirleyChiu
from .heightfield import Heightfield, seam_jump
from .mesh import Tile, build_tile
from .microfacet import GGX, Beckmann
from .realisations import correlation_lengths
from .threads import resolve_threads
from .tracer import Tracer
from .vec import principal_axes, spherical


def _tile(surface: Heightfield | Tile) -> Tile:
    return surface if isinstance(surface, Tile) else build_tile(surface)


@dataclass(frozen=True)
class SurfaceStats:
    """Height and slope statistics of a surface (lengths in the unit of its size).

    Slopes are those of the mesh's facets (``dz/dx``, ``dz/dy``), weighted
    by projected area; ``alpha = sqrt(2) x RMS slope`` is the Beckmann
    roughness that has the same slope variance.
    """

    shape: tuple[int, int]  # (ny, nx) samples
    size: tuple[float, float]  # (Lx, Ly)
    periodic: bool
    rms_height: float
    mean_slope: tuple[float, float]
    slope_covariance: tuple[tuple[float, float], tuple[float, float]]  # about the mean
    rms_slope: tuple[float, float]  # along x and y
    alpha: tuple[float, float]  # equivalent Beckmann roughness along x and y
    alpha_principal: tuple[float, float]  # along the principal axes u, v
    rotation_deg: float  # angle of u from x, in [-45, 45] (u is the principal axis nearer x)
    correlation_length: tuple[float, float]  # 1/e lag of the height autocorrelation along x and y; nan if > half
    seam_jump: tuple[float, float] | None  # see heightfield.seam_jump; None for a finite patch
    facets: int
    facet_area: float  # total area of the facets
    projected_area: float  # area of the macro-surface they cover

    @property
    def beckmann(self) -> Beckmann:
        """The equivalent (moment-matched) anisotropic Beckmann distribution."""
        return Beckmann(self.alpha_principal[0], self.alpha_principal[1], np.radians(self.rotation_deg))

    def to_dict(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}


def surface_stats(hf: Heightfield, tile: Tile | None = None) -> SurfaceStats:
    """Statistics of a heightfield and of its mesh (``tile``, built if not given)."""
    tile = build_tile(hf) if tile is None else tile
    n = tile.planes[:, :3]
    area = tile.mesh.area_faces * tile.scale**2
    w = area * n[:, 2]  # projected area of each facet
    slopes = np.stack([-n[:, 0] / n[:, 2], -n[:, 1] / n[:, 2]], -1)
    mean = w @ slopes / w.sum()
    centred = slopes - mean
    cov = (centred * w[:, None]).T @ centred / w.sum()
    var_u, var_v, rotation = principal_axes(cov)
    h = hf.height - hf.height.mean()
    return SurfaceStats(
        shape=hf.shape,
        size=hf.size,
        periodic=hf.periodic,
        rms_height=float(np.sqrt(np.mean(h**2))),
        mean_slope=(float(mean[0]), float(mean[1])),
        slope_covariance=((float(cov[0, 0]), float(cov[0, 1])), (float(cov[1, 0]), float(cov[1, 1]))),
        rms_slope=(float(np.sqrt(cov[0, 0])), float(np.sqrt(cov[1, 1]))),
        alpha=(float(np.sqrt(2 * cov[0, 0])), float(np.sqrt(2 * cov[1, 1]))),
        alpha_principal=(float(np.sqrt(2 * max(var_u, 0))), float(np.sqrt(2 * max(var_v, 0)))),
        rotation_deg=float(np.degrees(rotation)),
        correlation_length=correlation_lengths(h, hf.spacing, hf.periodic),
        seam_jump=seam_jump(hf.height) if hf.periodic else None,
        facets=len(area),
        facet_area=float(area.sum()),
        projected_area=float(w.sum()),
    )


# -- the normal distribution -------------------------------------------------


def project(function, partition: Partition, k: int = 8) -> np.ndarray:
    """Projected-solid-angle average of ``function(w)`` over each cell (midpoint rule, k x k nodes).

    ``function : (..., 3) -> (...)``; returns ``(n,)``, the cell-averaged
    quantity that a measured histogram estimates (DESIGN §3).
    """
    return function(partition.quadrature(k)).mean(axis=1)


@dataclass(frozen=True)
class MeasuredNDF:
    """The facets' normal distribution, binned.

    ``D[j]`` is the projected-solid-angle average of D over cell j,
    ``(1 / P_j) int_j D cos(theta_m) dwm``: the projected area of the facets
    whose normal falls in j, over the macro area and P_j.
    """

    partition: Partition
    D: np.ndarray  # (n,) 1/sr
    facets: int

    def normalisation(self) -> float:
        """``int D cos(theta_m) dwm``; 1 for a heightfield."""
        return float(self.D @ self.partition.projected_solid_angle)

    def compare(self, distribution, k: int = 8) -> dict:
        """Errors of an analytic ``distribution`` (with ``D(wm)``) against the measurement.

        ``relative_l2``: ``||D - D_model|| / ||D_model||`` weighted by P_j;
        ``total_variation``: the share of projected facet area that the
        model puts in other cells, ``1/2 sum P_j |D - D_model|``.
        """
        model = project(distribution.D, self.partition, k)
        P = self.partition.projected_solid_angle
        diff = self.D - model
        return {
            "relative_l2": float(np.sqrt(np.sum(P * diff**2) / np.sum(P * model**2))),
            "total_variation": float(0.5 * np.sum(P * np.abs(diff))),
        }

    def fit_ggx(self, like: Beckmann, k: int = 8) -> GGX:
        """GGX of the same anisotropy and rotation as ``like``, scaled to fit D in relative L2."""

        def error(log_s):
            s = np.exp(log_s)
            return self.compare(GGX(s * like.alpha_x, s * like.alpha_y, like.rotation), k)["relative_l2"]

        from scipy.optimize import minimize_scalar  # here: ~0.5 s to import, this fit alone needs it

        s = np.exp(minimize_scalar(error, bounds=(-3.0, 3.0), method="bounded").x)
        return GGX(s * like.alpha_x, s * like.alpha_y, like.rotation)


def measure_ndf(surface: Heightfield | Tile, partition: Partition | None = None) -> MeasuredNDF:
    """Area-weighted histogram of facet normals (:class:`MeasuredNDF`); default partition Shirley-Chiu 32."""
    tile = _tile(surface)
    partition = ShirleyChiu(32) if partition is None else partition
    n = tile.planes[:, :3]
    projected = tile.mesh.area_faces * n[:, 2]
    binned = np.bincount(partition.cell_of(n), weights=projected, minlength=partition.n)
    D = binned / (projected.sum() * partition.projected_solid_angle)
    return MeasuredNDF(partition, D, len(projected))


# -- masking -----------------------------------------------------------------

DEFAULT_THETA_DEG = tuple(range(0, 90, 5))
DEFAULT_PHI_DEG = tuple(range(0, 360, 45))


@dataclass(frozen=True)
class MeasuredMasking:
    """Facet-averaged masking ``G1(wo)`` on a grid of viewing directions.

    ``G1`` is traced: the share of facet points, drawn with density
    proportional to their projected area toward ``wo``, from which a ray
    toward ``wo`` escapes. ``G1_area`` is ``cos(theta_o) / int <wo.wm> D dwm``
    from the facets alone, equal to it in expectation on a periodic
    heightfield (module docstring). Arrays are ``(n_theta, n_phi)``.
    """

    theta: np.ndarray  # (n_theta,) radians
    phi: np.ndarray  # (n_phi,) radians
    G1: np.ndarray
    stderr: np.ndarray
    G1_area: np.ndarray
    unresolved: np.ndarray  # share of rays lost (a finite patch's sides); left out of G1
    rays: int

    @property
    def directions(self) -> np.ndarray:
        """``(n_theta, n_phi, 3)`` viewing directions."""
        return spherical(self.theta[:, None], self.phi[None, :])

    def compare(self, distribution, theta_max_deg: float = 70.0) -> dict:
        """Relative error ``G1_model / G1 - 1`` of a distribution's Smith G1.

        Returns the largest |error| over directions with theta <= ``theta_max_deg``,
        and the worst error per theta over all phi (``by_theta``).
        """
        model = distribution.G1(self.directions)
        with np.errstate(divide="ignore", invalid="ignore"):
            rel = model / self.G1 - 1
        worst = np.take_along_axis(rel, np.nanargmax(np.abs(rel), axis=1)[:, None], axis=1)[:, 0]
        keep = self.theta <= np.radians(theta_max_deg) + 1e-12
        return {
            "max_relative_error": float(np.nanmax(np.abs(rel[keep]))),
            "theta_max_deg": theta_max_deg,
            "by_theta": {f"{np.degrees(t):g}": float(e) for t, e in zip(self.theta, worst, strict=True)},
        }


def measure_masking(
    surface: Heightfield | Tile,
    theta_deg=DEFAULT_THETA_DEG,
    phi_deg=DEFAULT_PHI_DEG,
    rays: int = 20_000,
    seed: int = 0,
    threads: int = 0,
    tracer: Tracer | None = None,
) -> MeasuredMasking:
    """Trace the masking function G1(wo) of a surface's mesh (:class:`MeasuredMasking`).

    For each viewing direction, ``rays`` facet points are drawn (facet with
    probability proportional to its projected area toward wo, point uniform
    on it); each is moved off its facet along the normal and traced toward
    wo through the periodic surface. G1 is the share that escapes; its
    standard error is binomial. Directions run on ``threads`` threads (0: all
    cores), each with its own random stream, so results do not depend on it.
    """
    tile = _tile(surface)
    tracer = Tracer(tile) if tracer is None else tracer
    theta, phi = np.radians(np.asarray(theta_deg, dtype=float)), np.radians(np.asarray(phi_deg, dtype=float))
    vertices, faces = tile.mesh.vertices, tile.mesh.faces
    v0 = vertices.take(faces[:, 0], 0)
    e1, e2 = vertices.take(faces[:, 1], 0) - v0, vertices.take(faces[:, 2], 0) - v0
    n = tile.planes[:, :3]
    area = tile.mesh.area_faces
    macro = float(area @ n[:, 2])

    def one(wo: np.ndarray, stream: np.random.SeedSequence) -> tuple[float, float, float, float]:
        rng = np.random.default_rng(stream)
        facing = area * np.maximum(n @ wo, 0.0)  # projected area toward wo
        cumulative = np.cumsum(facing)
        # Sorted draws give facets in mesh order: neighbouring rays, coherent traversal.
        u = np.sort(rng.random(rays)) * cumulative[-1]
        f = np.minimum(np.searchsorted(cumulative, u, side="right"), len(faces) - 1)
        r1, r2 = np.sqrt(rng.random(rays)), rng.random(rays)
        points = v0.take(f, 0) + (r1 * (1 - r2))[:, None] * e1.take(f, 0) + (r1 * r2)[:, None] * e2.take(f, 0)
        tr = tracer.trace(points + tile.epsilon * n.take(f, 0), np.broadcast_to(wo, (rays, 3)), exclude=f)
        resolved = max(rays - len(tr.lost), 1)
        g = len(tr.escaped) / resolved
        return g, np.sqrt(g * (1 - g) / max(resolved - 1, 1)), wo[2] * macro / cumulative[-1], len(tr.lost) / rays

    wos = spherical(theta[:, None], phi[None, :]).reshape(-1, 3)
    streams = np.random.SeedSequence(seed).spawn(len(wos))
    with ThreadPoolExecutor(max_workers=resolve_threads(threads)) as pool:
        results = np.array(list(pool.map(one, wos, streams))).reshape(len(theta), len(phi), 4)
    return MeasuredMasking(theta, phi, *np.moveaxis(results, -1, 0), rays=rays)


# -- all of it -----------------------------------------------------------------


@dataclass(frozen=True)
class SurfaceReport:
    """Statistics, measured D and G1, and how the analytic models compare (:func:`analyse`)."""

    stats: SurfaceStats
    ndf: MeasuredNDF
    masking: MeasuredMasking | None
    models: dict  # name -> distribution: the moment-matched Beckmann and the best-fitting GGX

    def ndf_errors(self) -> dict:
        return {name: self.ndf.compare(dist) for name, dist in self.models.items()}

    def masking_errors(self) -> dict:
        """Per model: worst relative error of Smith G1 for theta <= 70 deg and over the whole grid."""
        if self.masking is None:
            return {}
        top = float(np.degrees(self.masking.theta.max()))
        out = {}
        for name, dist in self.models.items():
            low, full = self.masking.compare(dist, 70.0), self.masking.compare(dist, top)
            out[name] = {
                "max_relative_error_to_70deg": low["max_relative_error"],
                f"max_relative_error_to_{top:g}deg": full["max_relative_error"],
                "by_theta": full["by_theta"],
            }
        return out

    def closure(self) -> dict:
        """Traced G1 against the projected-area identity, in standard errors and absolute."""
        m = self.masking
        diff = m.G1 - m.G1_area
        with np.errstate(divide="ignore", invalid="ignore"):
            z = np.where(m.stderr > 0, diff / m.stderr, 0.0)
        return {"max_abs_difference": float(np.abs(diff).max()), "max_abs_z": float(np.abs(z).max())}

    def to_dict(self) -> dict:
        out = {
            "stats": self.stats.to_dict(),
            "ndf": {
                "partition": f"{self.ndf.partition.scheme} {self.ndf.partition.resolution}",
                "normalisation": self.ndf.normalisation(),
                "models": {name: _describe(dist) for name, dist in self.models.items()},
                "errors": self.ndf_errors(),
            },
        }
        if self.masking is not None:
            out["masking"] = {
                "rays_per_direction": self.masking.rays,
                "theta_deg": np.degrees(self.masking.theta).tolist(),
                "phi_deg": np.degrees(self.masking.phi).tolist(),
                "G1_mean_over_phi": self.masking.G1.mean(axis=1).tolist(),
                "max_unresolved": float(self.masking.unresolved.max()),
                "closure": self.closure(),
                "errors": self.masking_errors(),
            }
        return out


def _describe(dist) -> dict:
    return {
        "distribution": type(dist).__name__,
        "alpha_x": dist.alpha_x,
        "alpha_y": dist.alpha_y,
        "rotation_deg": float(np.degrees(dist.rotation)),
    }


def analyse(
    hf: Heightfield,
    rays: int = 20_000,
    partition: Partition | None = None,
    seed: int = 0,
    threads: int = 0,
    tile: Tile | None = None,
) -> SurfaceReport:
    """Measure everything about a surface; ``rays = 0`` skips the (traced) masking.

    Models are compared only when the surface has slopes along both
    principal axes (not for a plane or for grooves, whose D is a delta).
    """
    tile = build_tile(hf) if tile is None else tile
    stats = surface_stats(hf, tile)
    ndf = measure_ndf(tile, partition)
    models = {}
    if min(stats.alpha_principal) > 1e-6:
        models["Beckmann"] = stats.beckmann
        models["GGX"] = ndf.fit_ggx(stats.beckmann)
    masking = measure_masking(tile, rays=rays, seed=seed, threads=threads) if rays > 0 else None
    return SurfaceReport(stats, ndf, masking, models)
