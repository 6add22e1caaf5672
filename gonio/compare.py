"""Analytic models against a table: the metrics of their difference.

A table entry is the projected-solid-angle average of f_r over an incident
and an outgoing cell (DESIGN §3), so a model is compared after the same
averaging, never at cell centres: :mod:`gonio.projection` integrates it
over both cells, by default until each cell average is converged to 1e-3
relative, or to a tenth of the table's standard error there, where the
quadrature cannot change the comparison
(:func:`gonio.projection.project_converged`; its estimated error is
stated in the comparison); or with a fixed midpoint grid when ``grid`` is
given.

Metrics (:func:`compare`) weight every bin by ``P_i P_j``, the measure the
table's entries average over, so they are energies: the relative L2 error
``sqrt(sum P_i P_j (m - t)^2 / sum P_i P_j t^2)`` says what share of the
reflected lobe the model misplaces, and it is split into what the table's
errors alone account for: its Monte Carlo part and its surface part (the
table is of one finite piece of a random surface). The same differences
divided by the table's standard errors say whether the disagreement is
real: a chi-square per degree of freedom near 1 means the model is within
the errors. Which errors: ``error="surface"`` (the default where the table
has it) asks whether the model describes the *material*, the random process
the surface is drawn from; ``error="mc"`` whether it describes *this*
surface. The surface error is shared by the bins (a patch with steeper
slopes widens every lobe), so under it chi2/dof still means what it says
but its p-value is not given: that needs independent bins.

Fitting model families to a table by least squares is :mod:`gonio.fitting`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import foreign
from .binning import Directions
from .errors import GonioError
from .klems_xml import CIE_XYZ_OF_RGB
from .projection import GRID, project, project_converged
from .projection import nodes as nodes  # re-exported: compare is where users met the projection
from .projection import nodes_per_side as nodes_per_side
from .reciprocity import chi_square
from .table import BRDFTable
from .vec import principal_axes, unit


def done_cells(table: BRDFTable) -> np.ndarray:
    """Indices of the incident cells the table holds; refuses a table with none."""
    done = np.flatnonzero(table.stats["done"])
    if done.size == 0:
        raise GonioError("the table has no finished incident cell (an interrupted run: finish it with --resume)")
    return done


def incident_weights(table: BRDFTable) -> np.ndarray:
    """``P_i`` of each incident cell; 1 for collimated ``directions``, which have no extent. ``(n_in,)``"""
    if isinstance(table.incident, Directions):
        return np.ones(table.incident.n)
    return table.incident.projected_solid_angle


def pole_cell(table: BRDFTable) -> int:
    """The done incident cell nearest normal incidence."""
    done = done_cells(table)
    return int(done[np.argmax(table.incident.centers[done, 2])])


def lobe_moments(table: BRDFTable, channel: int = 0, values: np.ndarray | None = None) -> tuple[float, float, float]:
    """Beckmann roughness ``(alpha_u, alpha_v)`` of the lobe nearest normal incidence, and the angle of u.

    Near normal incidence the reflected energy ``f_ij P_j`` over half vectors
    is close to ``D(h) cos(theta_h) dh``, the distribution of facet slopes
    (Heitz 2014, §2.3): the slopes of the half vectors, weighted by it, have
    the surface's slope covariance, ``alpha^2 / 2`` per axis. A start for
    fits, not a measurement: the width of the incident cell widens it, and
    it saturates for wide lobes (half vectors of the upper hemisphere stay
    within 45 deg of the pole, and masking cuts the grazing tail; a Beckmann
    lobe of alpha 0.8 measures about 0.54). ``values (n_out,)``: another
    lobe at the same cell (e.g. a model's) measured the same way.
    """
    i = pole_cell(table)
    h = unit(table.incident.centers[i] + table.outgoing_cells(i).centers)
    up = h[:, 2] > 0  # (rgl nodes below the horizon hold nothing)
    slopes = np.where(up[:, None], -h[:, :2] / np.where(up, h[:, 2], 1.0)[:, None], 0.0)
    row = table.brdf[i, :, channel] if values is None else values
    energy = np.where(up, row * table.P_out[i], 0.0)
    mean = energy @ slopes / energy.sum()
    centred = slopes - mean
    var_u, var_v, rotation = principal_axes((centred * energy[:, None]).T @ centred / energy.sum())
    return float(np.sqrt(2 * max(var_u, 0))), float(np.sqrt(2 * max(var_v, 0))), rotation


def _bin_mask(table: BRDFTable, theta_max: float | None) -> np.ndarray:
    """``(n_in, n_out)`` bins kept: both cell centres within ``theta_max`` (radians); incident cells done."""
    keep_in = np.zeros(table.incident.n, bool)
    keep_in[done_cells(table)] = True
    keep_out = np.ones((table.incident.n, table.outgoing.n), bool)
    if theta_max is not None:
        keep_in &= table.incident.theta_center <= theta_max
        keep_out &= np.broadcast_to(table.outgoing.theta_center, keep_out.shape) <= theta_max
    mask = keep_in[:, None] & keep_out
    if not mask.any():
        raise GonioError(f"theta_max = {np.degrees(theta_max):.4g} deg leaves no cell to compare")
    return mask


@dataclass
class Comparison:
    """A model projected onto a table's cells, and how far apart they are.

    ``error``: the table's error the statistics use, "mc" or "surface".
    Per incident cell (``(n_in,)``, nan for cells left out): ``relative_l2``,
    ``max_abs`` (1/sr), ``albedo_table`` with ``albedo_stderr`` (of the
    chosen kind), ``albedo_model`` (over the whole outgoing hemisphere),
    ``chi2`` and ``dof`` (bins at least ``min_rays`` rays reached, where the
    error bars are Gaussian). Overall: the same over all kept bins;
    ``noise_l2`` and ``surface_l2``, the relative L2 error that the table's
    Monte Carlo and surface errors alone give (together, the floor of
    ``relative_l2``; ``surface_l2`` None without a surface error); and
    ``quadrature_error``, the projection's own estimated error.
    """

    model: object
    model_values: np.ndarray  # (n_in, n_out) projected model
    table_values: np.ndarray  # (n_in, n_out) of the compared channel
    table_stderr: np.ndarray  # (n_in, n_out), of the kind ``error``
    mask: np.ndarray  # (n_in, n_out) bins in the metrics
    relative_l2: np.ndarray
    max_abs: np.ndarray
    albedo_table: np.ndarray
    albedo_stderr: np.ndarray
    albedo_model: np.ndarray
    chi2: np.ndarray
    dof: np.ndarray
    error: str = "mc"
    overall: dict = field(default_factory=dict)
    channel: int = 0
    other_errors: np.ndarray | None = None  # (n_in, n_out) another table's errors, added in quadrature

    def in_units_of(self, table: BRDFTable, error: str) -> Comparison:
        """The same comparison in units of the table's ``error`` ("mc" or "surface"), without projecting again."""
        theta_max = self.overall.get("theta_max_deg")
        return compare(
            table,
            self.model,
            values=self.model_values,
            other_errors=self.other_errors,
            channel=self.channel,
            theta_max=None if theta_max is None else math.radians(theta_max),
            error=error,
        )

    def to_dict(self) -> dict:
        cells = [
            {
                "cell": i,
                "relative_l2": float(self.relative_l2[i]),
                "max_abs": float(self.max_abs[i]),
                "albedo_table": float(self.albedo_table[i]),
                "albedo_stderr": float(self.albedo_stderr[i]),
                "albedo_model": float(self.albedo_model[i]),
                "chi2_per_dof": float(self.chi2[i] / self.dof[i]) if self.dof[i] else None,
            }
            for i in range(len(self.relative_l2))
            if self.mask[i].any()
        ]
        return {"model": describe(self.model), **self.overall, "incident": cells}


def compare(
    table: BRDFTable,
    model,
    *,
    values: np.ndarray | None = None,
    channel: int = 0,
    theta_max: float | None = None,
    k_in: int | None = None,
    k_out: int | None = None,
    min_rays: int = 20,
    threads: int = 0,
    fitted: int = 0,
    grid: int | None = None,
    error: str | None = None,
    other_errors: np.ndarray | None = None,
    order: int | None = None,
) -> Comparison:
    """Project ``model`` onto the table's cells (or take ``values``, already projected) and measure the difference.

    ``order``: compare the table's scattering order 1, 2 or 3 (three and
    more) alone (:meth:`BRDFTable.order`). A model with ``cell_averages``
    (a stochastic one, :class:`gonio.smith_walk.SmithWalk`) gives its own
    cell averages of that order, and their errors join the table's.

    ``theta_max`` (radians) leaves out cells whose centre lies beyond it on
    either side, e.g. to see a model's error away from grazing angles.
    ``fitted``: parameters fitted to this table, taken off the degrees of freedom.
    ``k_in``, ``k_out``, ``grid``: a fixed midpoint grid, as in
    :func:`gonio.projection.project`; by default (none given) the projection
    is converged per cell (:func:`gonio.projection.project_converged`).
    ``error``: "surface" or "mc" (module docstring); by default the
    surface error where the table has it (:meth:`BRDFTable.default_error`).
    ``other_errors (n_in, n_out)``: the standard errors of ``values`` where
    they are another table's (nan where not known), added in quadrature.
    """
    if not 0 <= channel < len(table.channels):
        raise GonioError(f"channel {channel}: the table has channels 0 to {len(table.channels) - 1}")
    if order is not None:
        table = table.order(order)
    if values is None and hasattr(model, "cell_averages"):
        if table.symmetry == "isotropic":
            raise GonioError(
                f"{type(model).__name__} bins walks on full cells: compare it with a table of symmetry 'none'"
            )
        walked = getattr(model, "channels", 1)
        if walked not in (1, len(table.channels)):
            raise GonioError(
                f"{type(model).__name__} has {walked} channels and the table {len(table.channels)}: "
                "give it one Fresnel term, or one per channel of the table"
            )
        values, other_errors = model.cell_averages(table.incident, table.outgoing, order, channel)
    error = table.default_error() if error is None else error
    s = table.errors(error)[..., channel]  # refuses an error the table does not have
    if other_errors is not None:
        s = np.hypot(s, np.nan_to_num(other_errors))
    relative = table.symmetry == "isotropic"
    mask = _bin_mask(table, theta_max)  # refuses a table with no finished cell before projecting
    quadrature = {}
    if values is not None:
        mv = values
    elif grid is None and k_in is None and k_out is None:
        converged = project_converged(model, table.incident, table.outgoing, threads, relative, errors=s)
        mv = converged.values
        quadrature = {
            "quadrature_error": float(np.nanmax(converged.albedo_error(table.outgoing)[table.stats["done"]])),
            "quadrature_converged": converged.converged,
            "quadrature_evaluations": converged.evaluations,
        }
    else:
        mv = project(model, table.incident, table.outgoing, k_in, k_out, threads, grid or GRID, relative)
    t, s_mc = table.brdf[..., channel], table.stderr[..., channel]
    P_in, P_out = incident_weights(table), table.P_out
    d = np.where(mask, mv - t, 0.0)
    t_in = np.where(mask, t, 0.0)
    gaussian = mask & (s > 0) & (table.rays_per_bin()[..., channel] >= min_rays)
    z2 = np.where(gaussian, d**2 / np.where(s > 0, s, 1) ** 2, 0.0)
    dof = gaussian.sum(axis=1)
    cell = mask.any(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        rel = np.sqrt(np.sum(d**2 * P_out, axis=1) / np.sum(t_in**2 * P_out, axis=1))
    nan = np.full(table.incident.n, np.nan)
    result = Comparison(
        model=model,
        model_values=mv,
        table_values=t,
        table_stderr=s,
        mask=mask,
        relative_l2=np.where(cell, rel, nan),
        max_abs=np.where(cell, np.abs(d).max(axis=1), nan),
        albedo_table=np.where(cell, np.sum(t * P_out, axis=1), nan),
        albedo_stderr=np.where(cell, table.albedo_stderr(error)[:, channel], nan),
        albedo_model=np.where(cell, np.sum(mv * P_out, axis=1), nan),
        chi2=z2.sum(axis=1),
        dof=dof,
        error=error,
        channel=channel,
        other_errors=other_errors,
    )
    w = P_in[:, None] * P_out
    norm = np.sum(w * t_in**2)

    def part(sd) -> float:
        return float(np.sqrt(np.sum(w * np.where(mask, sd, 0.0) ** 2) / norm))

    surface_l2 = None
    if table.has_surface_error:
        s_surface = table.stderr_surface[..., channel]
        surface_l2 = part(np.sqrt(np.maximum(s_surface**2 - s_mc**2, 0.0)))
    test = chi_square(d[gaussian] / s[gaussian], fitted)
    if error == "surface":
        test["p_value"] = math.nan  # the bins share the surface: not independent
    result.overall = {
        "error": error,
        "relative_l2": float(np.sqrt(np.sum(w * d**2) / norm)),
        "noise_l2": part(s_mc),
        "surface_l2": surface_l2,
        "max_abs": float(np.abs(d).max()),
        "max_albedo_difference": float(np.nanmax(np.abs(result.albedo_model - result.albedo_table))),
        **test,
        "bins": int(mask.sum()),
        "theta_max_deg": None if theta_max is None else float(np.degrees(theta_max)),
        **quadrature,
    }
    return result


def other_table(path, like: BRDFTable) -> BRDFTable:
    """Another table to set against ``like``, on its cells: gonio's (.h5), Klems XML (.xml) or MERL (.binary).

    A MERL file is averaged over ``like``'s cells; the others must have them.
    """
    suffix = Path(path).suffix.lower()
    if suffix == ".xml":
        other = foreign.from_klems_xml(path)
    elif suffix in (".binary", ".merl"):
        return foreign.from_merl(path, like.incident, like.outgoing, like.symmetry)
    elif suffix in (".h5", ".hdf5"):
        other = BRDFTable.load(path)
    else:
        raise GonioError(f"--table {path}: a .h5 table, a Klems .xml or a MERL .binary file")
    if not (other.incident.same_as(like.incident) and other.outgoing.same_as(like.outgoing)):
        raise GonioError(
            f"--table {path} is on {other.incident.scheme} {other.incident.resolution} x {other.outgoing.scheme} "
            f"{other.outgoing.resolution} cells; the table is on {like.incident.scheme} {like.incident.resolution} x "
            f"{like.outgoing.scheme} {like.outgoing.resolution}: they must be the same"
        )
    if other.symmetry != like.symmetry:
        raise GonioError(f"--table {path} has symmetry {other.symmetry!r}, the table {like.symmetry!r}")
    return other


def other_channel(other: BRDFTable, like: BRDFTable, channel: int) -> tuple[np.ndarray, np.ndarray, str]:
    """``other``'s values and errors to set against channel ``channel`` of ``like``, and which they are.

    The channel of the same name; for a grey table against an RGB one, the
    luminous Y of its R, G, B (CIE 1931); for an RGB one against a grey, its one channel.
    """
    mine, theirs = [str(c) for c in like.channels], [str(c) for c in other.channels]
    errors = other.errors(other.default_error())
    if mine[channel] in theirs:
        k = theirs.index(mine[channel])
        return other.brdf[..., k], errors[..., k], f"its channel {theirs[k]}"
    if theirs == ["1"]:
        return other.brdf[..., 0], errors[..., 0], "its one channel"
    if theirs == ["R", "G", "B"] and mine == ["1"]:
        weights = CIE_XYZ_OF_RGB[1]
        return other.brdf @ weights, np.sqrt(errors**2 @ weights**2), "its luminous Y (CIE 1931) of R, G, B"
    raise GonioError(f"--table has channels {', '.join(theirs)}; the table's channel {mine[channel]} is not among them")


def describe(model) -> dict:
    """A model's type and parameters, JSON-ready (nested models and Fresnel terms included)."""
    if model is None or isinstance(model, (int, float, str, bool)):
        return model
    fields = getattr(model, "__dataclass_fields__", None)
    if fields is None:
        return repr(model)
    return {"type": type(model).__name__} | {
        name: describe(getattr(model, name)) for name, f in fields.items() if f.init and not name.startswith("_")
    }
