"""Figures (matplotlib, no display needed: figures are drawn off screen and saved)."""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from .binning import Partition, lift
from .heightfield import Heightfield
from .mesh import Tile
from .surface import SurfaceReport, project
from .vec import spherical


@dataclass(frozen=True)
class Panel:
    """One panel of a figure: ``draw(fig, ax)`` fills the axes ``ax``; ``polar`` axes; ``wide``: two columns."""

    draw: Callable
    polar: bool = False
    wide: bool = False


def panel_figure(panels: list[Panel], columns: int, size=(4.25, 4.25), title: str = "") -> Figure:
    """``panels`` laid out left to right, ``columns`` to a row (a wide one takes two), ``size`` inches each."""
    slots, row, column = [], 0, 0
    for panel in panels:
        span = 2 if panel.wide else 1
        if column + span > columns:
            row, column = row + 1, 0
        slots.append((row, column, span))
        column += span
    fig = Figure(figsize=(size[0] * columns, size[1] * (row + 1)), layout="constrained")
    grid = fig.add_gridspec(row + 1, columns)
    for panel, (r, c, span) in zip(panels, slots, strict=True):
        panel.draw(fig, fig.add_subplot(grid[r, c : c + span], projection="polar" if panel.polar else None))
    if title:
        fig.suptitle(title)
    return fig


def surface_figure(hf: Heightfield, tile: Tile, report: SurfaceReport, title: str = "") -> Figure:
    """Height map, slope histograms, measured D and G1 next to the report's models (:func:`surface_panels`)."""
    return panel_figure(surface_panels(hf, tile, report), 2, (5.5, 4.25), title)


def surface_panels(hf: Heightfield, tile: Tile, report: SurfaceReport) -> list[Panel]:
    """The panels of :func:`surface_figure`.

    Analytic D is shown projected on the same cells as the measurement, so
    the two are the same quantity (the projected-solid-angle cell average).
    Without a masking measurement the G1 panel shows the models alone.
    """
    stats, ndf, masking, models = report.stats, report.ndf, report.masking, report.models

    def heights(fig, ax):
        Lx, Ly = hf.size
        image = ax.imshow(hf.height, origin="lower", extent=(0, Lx, 0, Ly), cmap="gray", interpolation="nearest")
        fig.colorbar(image, ax=ax, label="height")
        ax.set(xlabel="x", ylabel="y", title=f"height map ({hf.shape[1]} x {hf.shape[0]}, rms {stats.rms_height:.3g})")

    def slopes(fig, ax):
        n = tile.planes[:, :3]
        for k, (axis, color) in enumerate((("x", "C0"), ("y", "C1"))):
            slope = -n[:, k] / n[:, 2]
            ax.hist(slope, bins=120, density=True, histtype="step", color=color, label=f"dz/d{axis}")
            sigma = stats.rms_slope[k]
            if sigma > 0:
                s = np.linspace(slope.min(), slope.max(), 400)
                gauss = np.exp(-0.5 * ((s - stats.mean_slope[k]) / sigma) ** 2) / (sigma * np.sqrt(2 * np.pi))
                ax.plot(s, gauss, color=color, ls=":", label=f"Gaussian, alpha_{axis} = {stats.alpha[k]:.3f}")
        ax.set(xlabel="facet slope", ylabel="density", title="slope histogram (facets, by projected area)")
        ax.legend(fontsize=8)

    def normals(fig, ax):
        part = ndf.partition
        theta_m = np.degrees(part.theta_center)
        shown = ndf.D > 0
        ax.semilogy(theta_m[shown], ndf.D[shown], "k.", ms=4, label="measured (mesh facets)")
        for (name, dist), marker in zip(models.items(), ("o", "s", "^"), strict=False):
            model = project(dist.D, part)
            keep = model > 1e-6 * ndf.D.max()
            ax.semilogy(
                theta_m[keep], model[keep], marker, mfc="none", ms=5, alpha=0.6, label=f"{name} {_alphas(dist)}"
            )
        ax.set(xlabel="theta_m of cell (deg)", ylabel="D, cell average (1/sr)")
        ax.set_title(f"normal distribution, {part.scheme} {part.resolution[0]}: int D cos = {ndf.normalisation():.6f}")
        ax.legend(fontsize=8)

    def shadowing(fig, ax):
        theta_o = np.degrees(masking.theta) if masking is not None else np.arange(0, 90, 5.0)
        phi = masking.phi if masking is not None else np.radians(np.arange(0, 360, 45.0))
        for j in range(0 if masking is None else len(masking.phi)):
            ax.errorbar(
                theta_o,
                masking.G1[:, j],
                yerr=masking.stderr[:, j],
                fmt=".",
                ms=3,
                color="k",
                alpha=0.5,
                label="traced (each phi)" if j == 0 else None,
            )
        t = np.linspace(0, min(89.9, theta_o.max() + 2), 300)
        for (name, dist), ls in zip(models.items(), ("-", "--", ":"), strict=False):
            w = spherical(np.radians(t)[:, None], phi[None, :])
            ax.plot(t, dist.G1(w).mean(axis=1), ls=ls, label=f"Smith-{name}, mean over phi")
        traced = (
            "not traced" if masking is None else f"{masking.rays:,} rays per direction x {masking.G1.size} directions"
        )
        ax.set(xlabel="theta_o (deg)", ylabel="G1(wo)", ylim=(0, 1.05), title=f"masking, {traced}")
        if models or masking is not None:
            ax.legend(fontsize=8)

    return [Panel(heights), Panel(slopes), Panel(normals), Panel(shadowing)]


def _alphas(dist) -> str:
    if dist.alpha_x == dist.alpha_y:
        return f"(alpha {dist.alpha_x:.3f})"
    return f"(alpha {dist.alpha_x:.3f} x {dist.alpha_y:.3f}, {np.degrees(dist.rotation):.0f} deg)"


def save(fig: Figure, path: Path | str) -> None:
    """Write a figure (format from the suffix) under a temporary name, renamed when complete."""
    path = Path(path)
    tmp = path.with_name(path.name + ".partial" + path.suffix)
    try:
        fig.savefig(tmp, dpi=110, format=path.suffix.lstrip(".").lower() or None)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


# -- BRDF tables and models -----------------------------------------------------------------


def _disk_image(values: np.ndarray, partition: Partition, n: int = 241) -> np.ndarray:
    """Per-cell ``values`` drawn on the hemisphere seen from above (orthographic: x = sin theta cos phi).

    Equal areas of the disk are equal projected solid angles, so every
    Shirley-Chiu cell covers the same area of the picture. ``(n, n)``, nan outside.
    """
    x = np.linspace(-1, 1, n)
    xy = np.stack(np.meshgrid(x, x), -1)
    inside = np.sum(xy**2, axis=-1) < 1
    out = np.full((n, n), np.nan)
    out[inside] = values[partition.cell_of(lift(xy[inside]))]
    return out


def _show_disk(fig, ax, image, title, cmap="inferno", symmetric=False, label="f_r (1/sr)", vmax=None):
    limit = np.nanmax(np.abs(image)) if symmetric else vmax
    shown = ax.imshow(
        image,
        origin="lower",
        extent=(-1, 1, -1, 1),
        cmap=cmap,
        vmin=-limit if symmetric else 0,
        vmax=limit,
        interpolation="nearest",
    )
    fig.colorbar(shown, ax=ax, shrink=0.8, label=label)
    ax.set(title=title, xlabel="sin(theta_o) cos(phi_o)", ylabel="sin(theta_o) sin(phi_o)", aspect="equal")


def _slice(wi: np.ndarray, plane: str, steps: int = 721) -> tuple[np.ndarray, np.ndarray]:
    """Signed angles (deg) and directions along a slice through the hemisphere. ``-> (m,), (m, 3)``

    ``"in"``: the plane of incidence, positive toward the mirror direction;
    ``"cross"``: through the mirror direction, perpendicular to that plane.
    """
    t = np.radians(np.linspace(-89.75, 89.75, steps))
    phi_i = np.arctan2(wi[1], wi[0]) if np.hypot(wi[0], wi[1]) > 1e-9 else 0.0
    forward = -np.array([np.cos(phi_i), np.sin(phi_i), 0.0])
    side = np.array([-np.sin(phi_i), np.cos(phi_i), 0.0])
    if plane == "in":
        return np.degrees(t), np.sin(t)[:, None] * forward + np.cos(t)[:, None] * np.array([0, 0, 1.0])
    mirror = np.array([-wi[0], -wi[1], wi[2]])
    return np.degrees(t), np.cos(t)[:, None] * mirror + np.sin(t)[:, None] * side


def _runs(cells: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The cells a slice crosses, in order, and the mean slice angle inside each."""
    starts = np.flatnonzero(np.r_[True, cells[1:] != cells[:-1]])
    return cells[starts], np.add.reduceat(t, starts) / np.diff(np.r_[starts, len(t)])


def _slice_cells(table, cell: int, plane: str):
    """The incident direction, the slice's angles and directions, and the outgoing cells it crosses (in order)."""
    wi = table.incident.centers[cell]
    if table.symmetry == "isotropic":  # outgoing cells are relative to phi_i = 0
        wi = spherical(table.incident.theta_center[cell], 0.0)
    t, wo = _slice(wi, plane)
    return (wi, t, wo, *_runs(table.outgoing_cells(cell).cell_of(wo), t))


def slice_values(table, cell: int, plane: str, channel: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A slice of incident cell ``cell`` (``plane`` "in" or "cross"): the mean signed angle (deg) in each
    outgoing cell it crosses, their f_r and Monte Carlo stderr. ``-> (m,), (m,), (m,)``"""
    _, _, _, cells, where = _slice_cells(table, cell, plane)
    return where, table.brdf[cell, cells, channel], table.stderr[cell, cells, channel]


def _plot_slice(ax, table, cell, plane, model=None, model_row=None, channel=0, lobe=False):
    wi, t, wo, cells, where = _slice_cells(table, cell, plane)
    f, s = table.brdf[cell, cells, channel], table.stderr[cell, cells, channel]
    cos_o = np.maximum(table.outgoing_cells(cell).centers[cells, 2], 0.0) if lobe else 1.0
    if lobe:
        ax.plot(np.radians(where), f * cos_o, "k.", ms=4, label="table (no error bars)")
    else:
        if table.has_surface_error:  # the material's error, wider and behind this surface's
            wide = table.stderr_surface[cell, cells, channel]
            ax.errorbar(where, f, yerr=wide, fmt="none", ecolor="0.65", lw=3, label="+- surface error (the material)")
        ax.errorbar(where, f, yerr=s, fmt="k.", ms=4, capsize=1.5, lw=0.8, label="table +- stderr (Monte Carlo)")
    if hasattr(model, "eval"):
        curve = model.eval(wi, wo)
        if lobe:
            ax.plot(np.radians(t), curve * wo[:, 2], "C0-", lw=1, label="model at cell centre")
        else:
            ax.plot(t, curve, "C0-", lw=1, label="model at the incident cell's centre")
    if model_row is not None:
        what = "model, cell average" if hasattr(model, "eval") else "other table"
        if lobe:
            ax.plot(np.radians(where), model_row[cells] * cos_o, "o", mfc="none", color="C3", ms=4, label=what)
        else:
            ax.plot(where, model_row[cells], "o", mfc="none", color="C3", ms=5, label=what)
    if not lobe:
        what = (
            "signed theta_o, plane of incidence (deg, +: forward)"
            if plane == "in"
            else "angle from the mirror direction, across the plane (deg)"
        )
        ax.set(xlabel=what, ylabel="f_r (1/sr)", xlim=(-90, 90))
        ax.legend(fontsize=7)


def brdf_figure(table, cell: int, comparison=None, title: str = "", channel: int = 0, light: float = 50.0) -> Figure:
    """One incident cell of a table, next to a model (or another table) if given (:func:`brdf_panels`), and the
    table on a sphere lit from ``light`` deg (:func:`sphere_panels`)."""
    panels = brdf_panels(table, cell, comparison, channel) + sphere_panels(table, comparison, channel, (light,))
    return panel_figure(panels, 4, title=title)


def brdf_panels(table, cell: int, comparison=None, channel: int = 0, albedo: bool = True) -> list[Panel]:
    """The panels of :func:`brdf_figure`.

    First the outgoing hemisphere (table, model cell averages, their
    difference; without a model the relative stderr) and the in-plane lobe
    ``f cos(theta_o)`` in polar form; then in-plane and cross-plane slices
    with error bars, and (``albedo``) the albedo against theta_i over all incident cells.
    ``comparison`` (from :func:`gonio.compare.compare`) supplies the model's
    cell averages, or another table's values; without it only the table is drawn.
    """
    part = table.outgoing_cells(cell)
    theta_i, phi_i = incident_thetas(table)[0][cell], np.degrees(table.incident.phi_center[cell])
    where = f"incident cell {cell} (mean theta {theta_i:.1f}, phi {phi_i:.1f} deg)"
    f = table.brdf[cell, :, channel]
    row = comparison.model_values[cell] if comparison is not None else None
    model = comparison.model if comparison is not None else None
    other = "model" if hasattr(model, "eval") or model is None else "other table"
    panels = [Panel(lambda fig, ax: _show_disk(fig, ax, _disk_image(f, part), f"table, {where}"))]
    if row is not None:
        rel = comparison.relative_l2[cell]
        difference = _disk_image(row - f, part)
        panels += [
            Panel(lambda fig, ax: _show_disk(fig, ax, _disk_image(row, part), f"{other} (cell averages)")),
            Panel(
                lambda fig, ax: _show_disk(
                    fig, ax, difference, f"{other} - table (relative L2 {rel:.3g})", "RdBu_r", True, "difference (1/sr)"
                )
            ),
        ]
    else:
        rel_err = np.divide(table.stderr[cell, :, channel], f, out=np.full(part.n, np.nan), where=f > 0)
        image = _disk_image(rel_err, part)
        top = float(np.nanpercentile(rel_err, 95)) if np.isfinite(rel_err).any() else 1.0  # rim bins of a ray or two
        title = "relative stderr, Monte Carlo (the top 5% of bins at the top colour)"
        panels.append(Panel(lambda fig, ax: _show_disk(fig, ax, image, title, "viridis", label="", vmax=top)))

    def lobe(fig, polar):
        polar.set_theta_zero_location("N")
        polar.set_theta_direction(-1)  # forward scattering (positive angles) on the right
        polar.tick_params(labelsize=7)
        polar.yaxis.set_major_locator(MaxNLocator(3))  # radial labels sit side by side at the foot
        polar.set_thetamin(-90)
        polar.set_thetamax(90)
        _plot_slice(polar, table, cell, "in", model, row, channel, lobe=True)
        polar.set_title("in-plane lobe, f cos(theta_o) (1/sr) on the radius")
        polar.legend(fontsize=6, loc="lower center", bbox_to_anchor=(0.5, -0.25))

    panels.append(Panel(lobe, polar=True))
    panels += [
        Panel(lambda fig, ax: _plot_slice(ax, table, cell, "in", model, row, channel), wide=True),
        Panel(lambda fig, ax: _plot_slice(ax, table, cell, "cross", model, row, channel)),
    ]
    return [*panels, albedo_panel(table, comparison, channel)] if albedo else panels


SPHERE_LIGHTS = (0.0, 50.0, 75.0)  # deg from the view: the lights of gonio's Mitsuba judge (scripts/render_accuracy.py)


def sphere_image(f, light_deg: float, size: int = 161) -> np.ndarray:
    """A unit sphere of BRDF ``f`` seen from +z (orthographic) under a directional light of irradiance 1.

    The way BRDF viewers show a material: the light ``light_deg`` from the view, turned toward +x. Each
    pixel's local frame has its normal n, its x axis the world's x projected on the tangent plane (its y
    where that vanishes) and its y axis ``n x x``, so that a table's x axis runs left to right across the
    sphere. ``f(wi, wo)``: ``(m, 3), (m, 3) -> (m,)`` in that frame. Returns the radiance
    ``f cos(theta_i)``, ``(size, size)`` (rows from the bottom), nan outside the sphere.
    """
    x = np.linspace(-1, 1, size)
    X, Y = np.meshgrid(x, x)
    inside = X**2 + Y**2 < 1
    n = np.stack([X[inside], Y[inside], np.sqrt(1 - X[inside] ** 2 - Y[inside] ** 2)], -1)
    ex = np.array([1.0, 0.0, 0.0]) - n[:, :1] * n  # world x on the tangent plane
    ey = np.array([0.0, 1.0, 0.0]) - n[:, 1:2] * n
    flat = np.linalg.norm(ex, axis=1) < 1e-6
    t = np.where(flat[:, None], ey, ex)
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    b = np.cross(n, t)
    a = np.radians(light_deg)
    light, view = np.array([np.sin(a), 0.0, np.cos(a)]), np.array([0.0, 0.0, 1.0])
    frame = np.stack([t, b, n], 1)  # (m, 3, 3): rows the local axes
    wi, wo = frame @ light, frame @ view
    lit = (wi[:, 2] > 0) & (wo[:, 2] > 0)
    radiance = np.zeros(len(n))
    radiance[lit] = np.nan_to_num(np.asarray(f(wi[lit], wo[lit]), float)) * wi[lit, 2]
    image = np.full(X.shape, np.nan)
    image[inside] = radiance
    return image


def sphere_panels(table, comparison=None, channel: int = 0, lights=SPHERE_LIGHTS, size: int = 161) -> list[Panel]:
    """The table on a sphere under each light (:func:`sphere_image`), from :meth:`BRDFTable.eval`; with a model
    (``comparison``), the model's sphere and the difference beside each. Another table is not drawn."""
    how = table._interpolation(None)
    how = "linear" if how == "nearest" else how  # a renderer's smooth reading, not the cells' steps
    model = comparison.model if comparison is not None and hasattr(comparison.model, "eval") else None
    panels = []
    for light in lights:
        mine = sphere_image(lambda wi, wo: table.eval(wi, wo, how)[:, channel], light, size)
        top = float(np.nanmax(mine)) if np.isfinite(mine).any() else 1.0
        title = f"table, light at {light:g} deg"
        panels.append(Panel(lambda fig, ax, im=mine, t=title, v=top: _show_sphere(fig, ax, im, t, v)))
        if model is None:
            continue
        theirs = sphere_image(lambda wi, wo: model.eval(wi, wo), light, size)
        peak = float(np.nanmax(theirs)) or 1.0
        l2 = float(np.sqrt(np.nansum((mine - theirs) ** 2) / np.nansum(theirs**2)))
        panels.append(Panel(lambda fig, ax, im=theirs, v=peak: _show_sphere(fig, ax, im, "model", v)))
        diff = (mine - theirs) / peak
        title = f"table - model, of its peak ({l2:.2%} rel. L2)"
        panels.append(Panel(lambda fig, ax, im=diff, t=title: _show_sphere(fig, ax, im, t, None, symmetric=True)))
    return panels


def _show_sphere(fig, ax, image, title, vmax, symmetric=False):
    limit = float(np.nanmax(np.abs(image))) if symmetric else vmax
    shown = ax.imshow(
        image,
        origin="lower",
        extent=(-1, 1, -1, 1),
        cmap="RdBu_r" if symmetric else "gray",
        vmin=-limit if symmetric else 0,
        vmax=limit,
        interpolation="nearest",
    )
    fig.colorbar(shown, ax=ax, shrink=0.8, label="relative difference" if symmetric else "radiance (irradiance 1)")
    ax.set(title=title, aspect="equal", xticks=[], yticks=[])
    ax.title.set_fontsize(8)


def albedo_panel(table, comparison=None, channel: int = 0) -> Panel:
    """The directional albedo against theta_i over all incident cells (and the model's, with ``comparison``)."""
    return Panel(lambda fig, ax: _plot_albedo(ax, table, comparison, channel))


def incident_thetas(table) -> tuple[np.ndarray, np.ndarray]:
    """Each incident cell's cos-weighted mean theta_i (deg), and its reach below and above that as x error bars."""
    mean, lo, hi = (np.degrees(a) for a in table.incident.theta_spread())
    return mean, np.stack([mean - lo, hi - mean])


def _plot_albedo(ax, table, comparison=None, channel=0):
    theta, reach = incident_thetas(table)
    albedo = table.albedo()[:, channel]
    err = table.albedo_stderr()[:, channel]
    done = table.stats["done"].astype(bool)
    ax.errorbar(theta[done], albedo[done], xerr=reach[:, done], fmt="none", ecolor="0.85", lw=0.8)
    ax.errorbar(theta[done], albedo[done], yerr=err[done], fmt="k.", ms=4, label="table +- stderr (Monte Carlo)")
    if comparison is not None:
        what = "model" if hasattr(comparison.model, "eval") else "other table"
        ax.plot(theta[done], comparison.albedo_model[done], "o", mfc="none", color="C3", label=what)
    ax.set(xlabel="theta_i, mean over the cell (grey: its extent, deg)", ylabel="directional albedo")
    ax.set_title("albedo vs theta_i")
    ax.legend(fontsize=7)


def fit_figure(fits: list, table, title: str = "", channel: int = 0) -> Figure:
    """Fitted models side by side: relative L2 error per incident cell against theta_i, and the albedo."""
    fig = Figure(figsize=(12, 4.5), layout="constrained")
    ax_e, ax_a = fig.subplots(1, 2)
    if title:
        fig.suptitle(title)
    theta = np.degrees(table.incident.theta_center)
    _plot_albedo(ax_a, table, None, channel)
    for k, f in enumerate(fits):
        c = f.comparison
        label = f"{f.family} (residual {f.residual:.3g})"
        ax_e.plot(theta, c.relative_l2, ".", color=f"C{k}", ms=5, label=label)
        ax_a.plot(theta, c.albedo_model, "_", color=f"C{k}", ms=9, label=f.family)
    ax_e.set(xlabel="theta_i of the incident cell (deg)", ylabel="relative L2 error", yscale="log")
    ax_e.set_title("fit error per incident cell")
    ax_e.legend(fontsize=7)
    ax_a.legend(fontsize=7)
    return fig
