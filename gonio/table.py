"""BRDFTable: the tabulated BRDF, its error bars and energy books, in HDF5.

The file layout is DESIGN §7 (format "gonio.brdf", format_version 1). A
table entry ``brdf[i, j, c]`` is the projected-solid-angle average of f_r
over incident cell i and outgoing cell j (DESIGN §3), in 1/sr.

Files are written cell by cell through :mod:`gonio.checkpoint`, kill-safe and resumable.
"""

from __future__ import annotations

import json
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path

import h5py
import numpy as np

from .binning import Directions, Partition, make_partition
from .checkpoint import FORMAT, FORMAT_VERSION, TableWriter
from .errors import GonioError
from .estimate import GROUPS, ORDERS, relative_error
from .reciprocity import Reciprocity, reciprocity

ENERGY_TERMS = ("reflected", "absorbed", "trapped", "unresolved")
BREAKDOWNS = ("by_bounce", "transmitted_by_order")  # energy terms that split another (by bounce, by order)
STATS = ("rays", "segments", "seconds")
INTERPOLATIONS = ("nearest", "linear", "linear-outgoing")  # of BRDFTable.eval


def gonio_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("gonio")
    except PackageNotFoundError:
        return "unknown"


@contextmanager
def _reading(path: Path):
    """The table file open for reading; a missing, unreadable or damaged one is a GonioError naming it."""
    if not path.exists():
        raise GonioError(f"table {str(path)!r} does not exist")
    try:
        with h5py.File(path, "r") as f:
            yield f
    except OSError as err:
        raise GonioError(f"table {str(path)!r} is not a readable HDF5 file ({err})") from None
    except KeyError as err:
        raise GonioError(f"table {str(path)!r} is damaged or incomplete: missing {err}") from None


def cells_done(path: Path | str) -> np.ndarray:
    """``/stats/done`` of a table or partial file, read without loading the rest. ``-> (n_in,) bool``"""
    with _reading(Path(path)) as f:
        return f["stats/done"][()].astype(bool)


BY_ORDER_ARRAYS = ("brdf", "stderr", "stderr_surface")  # under /by_order
BTDF_BY_ORDER_ARRAYS = ("btdf", "btdf_stderr", "btdf_stderr_surface")  # beside them, with transmission


@dataclass
class BRDFTable:
    """A tabulated BRDF over an incident and an outgoing partition.

    Attributes
    ----------
    brdf, stderr : (n_in, n_out, n_channels) float
        f_ij in 1/sr and its Monte Carlo standard error, for this exact
        surface (:mod:`gonio.estimate`). A bin no ray reached holds 0 with
        stderr 0; its 95% upper bound is ``3 / (rays * P_j)``.
    stderr_surface : (n_in, n_out, n_channels) float or None
        The standard error of f_ij as an estimate of the material, the random
        process the surface is drawn from (Monte Carlo included); nan where
        the surface has too few independent pieces to tell
        (``surface_error`` says which); None in tables older than it.
    channels : (n_channels,) wavelengths in nm, or names
    incident, outgoing : Partition
    energy : dict of (n_in, n_channels) arrays, ``ENERGY_TERMS`` plus "by_bounce"
        ``(n_in, max_bounces, n_channels)`` (and, with transmission by order,
        "transmitted_by_order" ``(n_in, ORDERS, n_channels)``); the terms of
        one cell not in :data:`BREAKDOWNS` sum to 1.
    energy_stderr_surface : dict of arrays shaped as ``energy``
        Their surface standard errors (``reflected`` is the albedo's).
    batches : (GROUPS, n_in, n_out, n_channels) float32 or None
        f_ij from each of :data:`gonio.estimate.GROUPS` fixed groups of
        pieces of surface alone, the same groups for every incident cell, and
        ``batch_rays (GROUPS, n_in)`` the rays that met them: the covariance
        of the surface error between bins (for fits).
    stats : dict of (n_in,) arrays: rays, segments, seconds, done
    scene : str
        The resolved scene as TOML.
    warnings : list of str
        What was wrong with the surface (:func:`gonio.realisations.surface_warnings`).
    surface_error : dict
        Where the surface error comes from (:meth:`gonio.realisations.Pieces.to_dict`).
    by_order : dict
        With ``effects.brdf_by_order = true``: ``brdf``, ``stderr`` and
        ``stderr_surface`` ``(n_in, ORDERS, n_out, n_channels)`` of the rays
        that left after 1, 2 and 3 or more bounces (they add up to ``brdf``);
        {} otherwise; with transmission also ``btdf``, ``btdf_stderr`` and
        ``btdf_stderr_surface`` of the same shape, the transmitted rays by the
        hits they made (they add up to ``btdf``). ``by_order_batches``
        ``(GROUPS, n_in, ORDERS, n_out, n_channels)``: the reflected orders'
        groups' estimates, as ``batches`` of the total.
    target_split : dict
        For ``surface.realisations = "auto"``: the realisations and rays the
        run worked out for its surface-error target, what it expected of
        them, and the scene they were worked out from (``scene`` is the one
        that ran); {} otherwise.
    """

    brdf: np.ndarray
    stderr: np.ndarray
    channels: np.ndarray
    incident: Partition
    outgoing: Partition
    energy: dict
    stats: dict
    scene: str = ""
    plan: str = ""  # JSON of gonio.plan.Plan: the stages that ran and those that were off
    symmetry: str = "none"  # "isotropic": rings of incidence, outgoing azimuth phi_o - phi_i
    btdf: np.ndarray | None = None  # (n_in, n_out, C) transmission, outgoing cells mirrored below the surface
    btdf_stderr: np.ndarray | None = None
    stderr_surface: np.ndarray | None = None
    btdf_stderr_surface: np.ndarray | None = None
    energy_stderr_surface: dict = field(default_factory=dict)
    batches: np.ndarray | None = None
    batch_rays: np.ndarray | None = None
    warnings: list = field(default_factory=list)
    surface_error: dict = field(default_factory=dict)
    pooling: dict = field(default_factory=dict)  # the symmetries pooled (gonio.pooling), {} for none
    target_split: dict = field(default_factory=dict)  # realisations = "auto" worked out (gonio.run.resolved)
    by_order: dict = field(default_factory=dict)  # brdf, stderr, stderr_surface (n_in, ORDERS, n_out, C), if asked
    by_order_batches: np.ndarray | None = None  # (GROUPS, n_in, ORDERS, n_out, C) float32: the orders' groups
    images: np.ndarray | None = None  # (n_in, n_out) distinct cell pairs pooled into each bin
    unpooled: dict = field(default_factory=dict)  # brdf, stderr, ... of each cell pair alone, when pooled
    complete: bool = True
    created: str = field(default_factory=lambda: datetime.now(UTC).isoformat(timespec="seconds"))
    version: str = field(default_factory=gonio_version)

    @classmethod
    def empty(
        cls,
        incident: Partition,
        outgoing: Partition,
        channels,
        max_bounces: int,
        scene: str,
        transmission=False,
        by_order=False,
    ) -> BRDFTable:
        """A table with no cell done yet (a BTDF and a transmitted energy term if ``transmission``; orders if asked)."""
        channels = np.asarray(channels)
        n_in, n_out, nc = incident.n, outgoing.n, len(channels)
        energy = {term: np.zeros((n_in, nc)) for term in ENERGY_TERMS + (("transmitted",) if transmission else ())}
        energy["by_bounce"] = np.zeros((n_in, max_bounces, nc))
        if transmission and by_order:
            energy["transmitted_by_order"] = np.zeros((n_in, ORDERS, nc))
        table_stats = {name: np.zeros(n_in) for name in STATS}
        table_stats["rays"] = np.zeros(n_in, np.int64)
        table_stats["segments"] = np.zeros(n_in, np.int64)
        table_stats["done"] = np.zeros(n_in, bool)

        def per_bin():
            return np.zeros((n_in, n_out, nc))

        return cls(
            brdf=per_bin(),
            stderr=per_bin(),
            stderr_surface=per_bin(),
            channels=channels,
            incident=incident,
            outgoing=outgoing,
            energy=energy,
            energy_stderr_surface={term: np.zeros_like(values) for term, values in energy.items()},
            batches=np.zeros((GROUPS, n_in, n_out, nc), np.float32),
            batch_rays=np.zeros((GROUPS, n_in)),
            stats=table_stats,
            scene=scene,
            complete=False,
            btdf=per_bin() if transmission else None,
            btdf_stderr=per_bin() if transmission else None,
            btdf_stderr_surface=per_bin() if transmission else None,
            by_order={
                name: np.zeros((n_in, ORDERS, n_out, nc))
                for name in BY_ORDER_ARRAYS + (BTDF_BY_ORDER_ARRAYS if transmission else ())
            }
            if by_order
            else {},
            by_order_batches=np.zeros((GROUPS, n_in, ORDERS, n_out, nc), np.float32) if by_order else None,
        )

    def store(self, i: int, e, m) -> None:
        """Incident cell ``i`` from its :class:`gonio.estimate.Estimates` ``e`` and the Moments ``m`` they came from."""
        self.brdf[i], self.stderr[i], self.stderr_surface[i] = e.brdf, e.stderr, e.stderr_surface
        if e.btdf is not None:
            self.btdf[i], self.btdf_stderr[i] = e.btdf, e.btdf_stderr
            self.btdf_stderr_surface[i] = e.btdf_stderr_surface
        for term in self.energy:
            self.energy[term][i] = e.energy[term]
            self.energy_stderr_surface[term][i] = e.energy_stderr_surface[term]
        self.batches[:, i], self.batch_rays[:, i] = e.batches, e.batch_rays
        for name, values in self.by_order.items():
            values[i] = e.by_order[name]
        if self.by_order_batches is not None:
            self.by_order_batches[:, i] = e.by_order["batches"]
        self.stats["rays"][i], self.stats["segments"][i] = m.rays, m.segments
        self.stats["seconds"][i], self.stats["done"][i] = m.seconds, True

    # -- derived quantities ---------------------------------------------------

    @property
    def P_out(self) -> np.ndarray:
        """``P_j`` of the outgoing cells of every incident cell, ``(n_in, n_out)``: one row repeated, but on
        the rgl layout, whose cells follow each incident node's lobe."""
        P = self.outgoing.projected_solid_angle
        return P if P.ndim == 2 else np.broadcast_to(P, (self.incident.n, len(P)))

    def outgoing_cells(self, i: int) -> Partition:
        """The outgoing cells of incident cell ``i`` (:meth:`gonio.binning.Partition.cells`)."""
        return self.outgoing.cells(i)

    def albedo(self) -> np.ndarray:
        """Directional-hemispherical reflectance of each incident cell: ``sum_j f_ij P_j``. ``(n_in, n_channels)``"""
        return np.einsum("ijc,ij->ic", self.brdf, self.P_out)

    def albedo_stderr(self, error: str = "mc") -> np.ndarray:
        """Standard error of :meth:`albedo`. ``(n_in, n_channels)``

        ``error="mc"``: the smaller of two upper bounds.

        - ``sqrt(a (1 - a) / N)`` from the cell's ``N`` rays. Each ray
          carries a reflected weight ``w`` in [0, 1] (Fresnel factors, facet
          albedos and the parts of a split ray never add up to more than the
          power it started with), so ``Var(w) = E[w^2] - a^2 <= E[w] - a^2 =
          a (1 - a)``. It is exact for unit weights and independent rays,
          and stratified or quasi-random rays only do better.
        - ``sqrt(sum_j (s_ij P_j)^2)``, the bins' errors as if independent.
          The bins of one cell share its rays, and their covariance is
          negative (a ray in one bin is missing from the others). The first
          bound is far tighter for a bright cell (``a`` near 1). This one is
          tighter for a dark cell, and not a bound with transmission, where
          the parts of one ray can reach several bins; it is left out there.

        ``"surface"``: the surface error of the reflected energy, from the pieces of surface.
        """
        if error == "surface":
            self.errors("surface")  # refuses a table that has none
            return self.energy_stderr_surface["reflected"]
        a = self.albedo()
        rays = self.stats["rays"].astype(float)[:, None]
        if self.pooling:  # the albedo of a pooled table is the mean of its incident cell's images
            rays = rays * np.asarray(self.pooling["incident_images"], float)[:, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            binomial = np.where(rays > 0, np.sqrt(np.clip(a * (1 - a), 0, None) / rays), np.inf)
        if self.btdf is not None:
            return binomial
        bins = np.sqrt(np.einsum("ijc,ij->ic", self.stderr**2, self.P_out**2))
        return np.fmin(bins, binomial)

    @property
    def has_surface_error(self) -> bool:
        """Whether the table knows its surface error (a new enough table, on a surface with enough pieces)."""
        return self.stderr_surface is not None and bool(self.surface_error.get("estimable", False))

    def errors(self, error: str = "mc") -> np.ndarray:
        """The standard errors of :attr:`brdf` of one kind: "mc" (this surface) or "surface" (the material)."""
        if error == "mc":
            return self.stderr
        if error != "surface":
            raise GonioError(f"error = {error!r}: must be 'mc' (Monte Carlo) or 'surface' (the material)")
        if self.stderr_surface is None:
            raise GonioError("the table has no surface error (written by a gonio older than /stderr_surface)")
        if not self.has_surface_error:
            raise GonioError(f"the table has no surface error: {self.surface_error.get('note', 'unknown why')}")
        return self.stderr_surface

    def default_error(self) -> str:
        """The error comparisons use unless told: "surface" where the table knows it, else "mc"."""
        return "surface" if self.has_surface_error else "mc"

    def energy_closure(self) -> np.ndarray:
        """``reflected + absorbed + trapped + unresolved (+ transmitted) - 1`` per cell. ``(n_in, n_channels)``"""
        return sum(self.energy[t] for t in self.energy if t not in BREAKDOWNS) - 1.0

    def relative_error(self, mass: float = 0.9, error: str = "mc") -> np.ndarray:
        """:func:`gonio.estimate.relative_error` of every incident cell, of one kind of error. ``(n_in, n_channels)``"""
        return relative_error(self.brdf, self.errors(error), self.P_out, mass)

    def surface_part(self) -> np.ndarray:
        """The surface error with the Monte Carlo part taken out: what more rays cannot lower. ``(n_in, n_out, C)``"""
        return np.sqrt(np.maximum(self.errors("surface") ** 2 - self.stderr**2, 0.0))

    def order(self, k: int) -> BRDFTable:
        """The table of scattering order ``k`` alone (1, 2, or 3 for three and more), from :attr:`by_order`.

        Its ``brdf`` and both errors are the order's, its groups its own, its
        reflected energy the order's energy by bounce; the surface error of
        order 3's energy is the sum of its bounces' (a bound: they are not
        independent). With transmission its ``btdf``, errors and transmitted
        energy are the order's too. Everything else is the table's.
        """
        if not self.by_order:
            raise GonioError("the table has no BRDF by order: simulate it with [effects] brdf_by_order = true")
        if k not in range(1, ORDERS + 1):
            raise GonioError(f"order {k!r}: must be 1, 2 or 3 (3: three bounces and more)")
        bounces = slice(k - 1, None if k == ORDERS else k)
        energy = dict(self.energy, reflected=self.energy["by_bounce"][:, bounces].sum(1))
        surface = dict(self.energy_stderr_surface)
        if "by_bounce" in surface:
            surface["reflected"] = surface["by_bounce"][:, bounces].sum(1)
        through = {}
        if "btdf" in self.by_order:
            through = {name: self.by_order[name][:, k - 1] for name in BTDF_BY_ORDER_ARRAYS}
            energy["transmitted"] = self.energy["transmitted_by_order"][:, k - 1]
            surface["transmitted"] = self.energy_stderr_surface["transmitted_by_order"][:, k - 1]
        return replace(
            self,
            **through,
            brdf=self.by_order["brdf"][:, k - 1],
            stderr=self.by_order["stderr"][:, k - 1],
            stderr_surface=self.by_order["stderr_surface"][:, k - 1],
            batches=None if self.by_order_batches is None else self.by_order_batches[:, :, k - 1],
            energy=energy,
            energy_stderr_surface=surface,
            by_order={},
            by_order_batches=None,
            unpooled={  # each cell pair's own values of the order, for reciprocity
                name: self.unpooled[f"by_order_{name}"][:, k - 1]
                for name in BY_ORDER_ARRAYS + BTDF_BY_ORDER_ARRAYS
                if f"by_order_{name}" in self.unpooled
            },
        )

    def rays_per_bin(self) -> np.ndarray:
        """Rays that reached each bin, ``f_ij P_j x rays_i`` (exact for unit weights). ``(n_in, n_out, C)``"""
        return self.brdf * self.P_out[:, :, None] * self.stats["rays"][:, None, None]

    def reciprocity_error(self, min_rays: int = 20) -> Reciprocity:
        """f_ij against f_ji in units of the error bars (:func:`gonio.reciprocity.reciprocity`)."""
        return reciprocity(self, min_rays)

    @property
    def lobe_layout(self) -> bool:
        """Whether the outgoing cells follow each incident node's lobe (the rgl layout, :mod:`gonio.lobe`)."""
        return self.outgoing.scheme == "rgl"

    def eval(self, wi: np.ndarray, wo: np.ndarray, interpolation: str | None = None) -> np.ndarray:
        """f_r(wi, wo) in 1/sr: the value of the cells that hold wi and wo, or interpolated between them.

        ``interpolation="nearest"``: piecewise constant over the cells (the
        nearest tabulated direction for a ``directions`` incident side).
        ``"linear"``: continuous in both directions, never negative, and the
        mean over every pair of cells is the table's value there
        (:mod:`gonio.interpolation`). ``"linear-outgoing"``: the same over
        the outgoing directions, the incident cell's own row: continuous in
        wo, and the albedo at every wi is its cell's. On the rgl layout
        ``"linear"`` is the reconstruction of the RGL format's readers
        (Mitsuba's ``measured``: :func:`gonio.pointvalue.reconstruct`),
        between incident nodes too, and ``"linear-outgoing"`` the same from
        the nearest node alone. By default (None): ``"linear"`` on the rgl
        layout, ``"nearest"`` on the others. Directions below the horizon
        (z < 0) give 0; zero-length or non-finite directions, and incident
        cells not simulated, give nan.

        Parameters
        ----------
        wi, wo : (..., 3) float
            Directions toward the light and the viewer, local frame; broadcast together.

        Returns
        -------
        (..., n_channels) float
        """
        return self._lookup(self.brdf, wi, wo, self._interpolation(interpolation))

    def _interpolation(self, interpolation: str | None) -> str:
        if interpolation is None:
            return "linear" if self.lobe_layout else "nearest"
        if interpolation not in INTERPOLATIONS:
            raise GonioError(
                f"interpolation = {interpolation!r}: must be one of {', '.join(map(repr, INTERPOLATIONS))}"
            )
        return interpolation

    def stderr_at(self, wi: np.ndarray, wo: np.ndarray, error: str = "mc", interpolation: str | None = None):
        """The standard error of :meth:`eval` at the same directions, of one kind (:meth:`errors`).

        On cell layouts the error of the cell that holds the pair; on the rgl layout, that of its
        reconstruction from the cells it reads (taken as independent). ``-> (..., n_channels)``
        """
        interpolation = self._interpolation(interpolation)
        if not self.lobe_layout:
            return self._lookup(self.errors(error), wi, wo)
        return self._lookup(self.errors(error), wi, wo, interpolation, error=True)

    def cells_at(self, wi: np.ndarray, wo: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The incident cell nearest ``wi``, and its outgoing cell that holds ``wo`` (:func:`gonio.lookup.cells_at`)."""
        from .lookup import cells_at

        return cells_at(self, wi, wo)

    def _lookup(self, values: np.ndarray, wi, wo, interpolation: str = "nearest", error: bool = False) -> np.ndarray:
        from .lookup import lookup

        return lookup(self, values, wi, wo, interpolation, error)

    # -- files ------------------------------------------------------------------

    def save(self, path: Path | str, overwrite: bool = False) -> Path:
        """Write the whole table to ``path`` (via a temporary name; see module docstring)."""
        path = Path(path)
        if path.exists() and not overwrite:
            raise GonioError(f"output {str(path)!r} exists; pass overwrite=True (--overwrite) to replace it")
        with TableWriter(path, self) as writer:
            for i in np.flatnonzero(self.stats["done"]):
                writer.write_cell(self, int(i))
            writer.finish(self.complete)
        return path

    @classmethod
    def load(cls, path: Path | str) -> BRDFTable:
        """Read a table written by :meth:`save` or ``gonio simulate`` (a ``.partial`` file too)."""
        path = Path(path)
        with _reading(path) as f:
            return cls._read(f, path)

    @classmethod
    def _read(cls, f: h5py.File, path: Path) -> BRDFTable:
        if f.attrs.get("format") != FORMAT:
            raise GonioError(f"{str(path)!r} is not a gonio table (attribute format = {f.attrs.get('format')!r})")
        version = int(f.attrs.get("format_version", -1))
        if version != FORMAT_VERSION:
            raise GonioError(f"{str(path)!r} has format_version {version}; this gonio reads {FORMAT_VERSION}")
        channels = f["channels"][()]
        if channels.dtype.kind in "SO":
            channels = np.array([c.decode() if isinstance(c, bytes) else c for c in channels])
        energy = {name: f["energy"][name][()] for name in f["energy"]}

        def optional(name):
            return f[name][()] if name in f else None

        surface_energy = f.get("energy_stderr_surface")
        incident = _read_partition(f["incident"])
        return cls(
            brdf=f["brdf"][()],
            stderr=f["stderr"][()],
            channels=channels,
            incident=incident,
            outgoing=_read_partition(f["outgoing"], incident),
            energy=energy,
            stats={name: f["stats"][name][()] for name in f["stats"]},
            scene=str(f.attrs["scene"]),
            plan=str(f.attrs.get("plan", "")),
            btdf=optional("btdf"),
            btdf_stderr=optional("btdf_stderr"),
            stderr_surface=optional("stderr_surface"),
            btdf_stderr_surface=optional("btdf_stderr_surface"),
            energy_stderr_surface={} if surface_energy is None else {k: v[()] for k, v in surface_energy.items()},
            batches=optional("surface_batches/brdf"),
            batch_rays=optional("surface_batches/rays"),
            warnings=json.loads(f.attrs.get("warnings", "[]")),
            surface_error=json.loads(f.attrs.get("surface_error", "{}")),
            pooling=json.loads(f.attrs.get("pooling", "{}")),
            target_split=json.loads(f.attrs.get("target_split", "{}")),
            by_order={k: v[()] for k, v in f["by_order"].items()} if "by_order" in f else {},
            by_order_batches=optional("surface_batches/by_order"),
            images=optional("pooling/images"),
            unpooled={k: v[()] for k, v in f["unpooled"].items()} if "unpooled" in f else {},
            symmetry=str(f.attrs.get("symmetry", "none")),
            complete=bool(f.attrs["complete"]),
            created=str(f.attrs["created"]),
            version=str(f.attrs["gonio_version"]),
        )


def _read_partition(group: h5py.Group, incident: Partition | None = None) -> Partition:
    """The cells stored in ``group``; an rgl receiver's need their ``incident`` nodes."""
    scheme = group.attrs["scheme"]
    scheme = scheme.decode() if isinstance(scheme, bytes) else str(scheme)
    if scheme == "rgl":
        from .lobe import RGLIncident, RGLReceiver

        resolution = [int(v) for v in np.atleast_1d(group.attrs["resolution"])]
        if incident is None:
            return RGLIncident(*resolution)
        return RGLReceiver.from_arrays(incident, resolution[0], {k: group[k][()] for k in group})
    if scheme == "directions":
        return Directions(group["theta_center"][()], group["phi_center"][()])
    if scheme == "klems":
        resolution = group.attrs["resolution"]
        return make_partition(scheme, resolution.decode() if isinstance(resolution, bytes) else str(resolution))
    resolution = [int(v) for v in np.atleast_1d(group.attrs["resolution"])]
    return make_partition(scheme, resolution[0] if scheme == "shirley-chiu" else resolution)
