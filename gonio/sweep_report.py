"""One page over a sweep: how the albedo, the lobe, the energy books and the cost move with the swept keys.

``gonio report A.h5 B.h5 ...`` (or ``gonio sweep ... --report``). The swept
keys are found, not told: they are the scene keys whose values differ
between the tables. With one numeric key the figures are drawn against its
value; otherwise against the sweep point, labelled with its values. Every
albedo and energy share carries the table's own error bars, of the kind the
table knows best (the surface error where the table has it, else the Monte
Carlo error). The lobe width is the Beckmann alpha of the second moments of
the half-vector slopes at the incident cell nearest the pole
(:func:`gonio.compare.lobe_moments`): near normal incidence, single
scattering on mirror facets, it follows the surface's alpha (Heitz 2014,
§2.3), widened by the incident cell and saturating for wide lobes, so the
page sets beside it the same moment of a Beckmann-Smith lobe of the scene's
alpha on the same cells. Its error is not estimated (the bins' surface
errors are correlated); the page says so.
"""

from __future__ import annotations

import html
import os
import tomllib
from pathlib import Path

import numpy as np

from .compare import lobe_moments, pole_cell
from .errors import GonioError
from .files import writable
from .fitting import build
from .report import energy_error, page, panel_images, rows_html
from .table import BRDFTable

THETAS = (0.0, 30.0, 60.0, 80.0)  # incidences (deg) whose albedo is followed across the sweep
LOST = ("absorbed", "trapped", "unresolved", "transmitted")  # the energy terms besides the reflected


def sweep_output(paths: list, output: str | None, overwrite: bool) -> Path:
    """Where the page over ``paths`` goes: ``output``, else beside the first, named by the stems' common start."""
    if output is None:
        stem = os.path.commonprefix([Path(p).stem for p in paths])  # noqa: RUF071 (sweep tables: <stem>_<point>.h5)
        stem = stem.rsplit("_", 1)[0] if "_" in stem else stem.rstrip("=.,-")
        output = Path(paths[0]).with_name(f"{stem}_sweep.html" if stem else "sweep.html")
    writable(Path(output), overwrite, paths)  # before any work
    return Path(output)


def flat(scene: dict, prefix: str = "") -> dict:
    """``{"section.key": value}`` of a scene's TOML tables."""
    out = {}
    for key, value in scene.items():
        name = f"{prefix}{key}"
        out |= flat(value, name + ".") if isinstance(value, dict) else {name: value}
    return out


def swept(tables: list[BRDFTable]) -> dict[str, list]:
    """The scene keys whose values differ between ``tables``, with each table's value (None where absent)."""
    scenes = [flat(tomllib.loads(t.scene)) for t in tables]
    keys = sorted({k for s in scenes for k in s})
    return {k: [s.get(k) for s in scenes] for k in keys if len({repr(s.get(k)) for s in scenes}) > 1}


def nearest_cell(table: BRDFTable, theta_deg: float) -> int:
    """The done incident cell whose cos-weighted mean theta is nearest ``theta_deg``."""
    done = np.flatnonzero(table.stats["done"])
    mean = np.degrees(table.incident.theta_spread()[0][done])
    return int(done[np.argmin(np.abs(mean - theta_deg) + 1e-6 * np.abs(table.incident.phi_center[done]))])


SHORT = 40  # characters: a longer label is shown in legends by its point's number (the page's table has it whole)


def sweep_axis(keys: dict[str, list], n: int) -> tuple[np.ndarray, str, list[str], list[tuple[str, np.ndarray]]]:
    """The points' positions on the figures' axis, its label, each point's label, and the lines drawn.

    The axis is the numeric swept key of most values (floats before
    integers); the other keys split the points into lines (one per
    combination of their values). Without a numeric key, or when no line
    would join two points, the axis is the sweep point, numbered from 1.
    Labels and line names longer than :data:`SHORT` become point numbers.
    """
    labels = [", ".join(f"{k} = {v[i]}" for k, v in keys.items()) or f"table {i + 1}" for i in range(n)]
    numeric = [k for k, v in keys.items() if all(isinstance(a, int | float) and not isinstance(a, bool) for a in v)]
    if numeric:
        # the axis: the key of most values, a continuous one (floats) before a count
        axis = max(numeric, key=lambda k: (len(set(keys[k])), any(isinstance(a, float) for a in keys[k])))
        lines: dict[str, list[int]] = {}
        for i in range(n):
            lines.setdefault(", ".join(f"{k} = {v[i]}" for k, v in keys.items() if k != axis), []).append(i)
        if any(len(m) > 1 for m in lines.values()):
            named = [(_short(name, m), np.array(m)) for name, m in lines.items()]
            return np.array(keys[axis], float), axis, [_short(label, [i]) for i, label in enumerate(labels)], named
    return (
        np.arange(1.0, n + 1),
        "sweep point",
        [_short(label, [i]) for i, label in enumerate(labels)],
        [("", np.arange(n))],
    )


def _short(label: str, points: list[int]) -> str:
    """``label``, or the numbers of its points where it is too long for a legend."""
    if len(label) <= SHORT:
        return label
    return ("point " if len(points) == 1 else "points ") + ", ".join(str(i + 1) for i in points)


LINE_STYLES = ("-", "--", ":", "-.")


def sweep_panels(tables: list[BRDFTable], channels: list[int], axis: tuple) -> list:
    """The figures of the page: albedo against theta_i and against the sweep, lobe width, lost energy, lobes, cost."""
    from .plot import Panel, incident_thetas, slice_values

    x, xlabel, labels, lines = axis

    def draw(ax, y, error=None, marker="o", color=None, label="", **style):
        """``y`` (one value per table) against the sweep, one line per combination of the other keys."""
        for g, (name, members) in enumerate(lines):
            m = members[np.argsort(x[members])]
            shown = ", ".join(filter(None, (label, name)))
            e = None if error is None else error[m]
            ax.errorbar(x[m], y[m], yerr=e, fmt=marker, ls=LINE_STYLES[g % 4], color=color, ms=4, label=shown, **style)
        ax.set_xlabel(xlabel)
        if xlabel == "sweep point":
            ax.set_xticks(x)
        elif np.all(x > 0) and x.max() / x.min() > 8:
            ax.set_xscale("log")
        ax.legend(fontsize=7)

    def at(theta: float, value) -> np.ndarray:
        """``value(table, cell, channel)`` of each table at its done cell nearest ``theta`` (deg)."""
        return np.array([value(t, nearest_cell(t, theta), c) for t, c in zip(tables, channels, strict=True)], float)

    def albedo_curves(fig, ax):
        for k, (t, c) in enumerate(zip(tables, channels, strict=True)):
            done = t.stats["done"].astype(bool)
            theta = incident_thetas(t)[0][done]
            o = np.argsort(theta)
            albedo = t.albedo()[done, c][o]
            error = t.albedo_stderr(t.default_error())[done, c][o]
            ax.errorbar(theta[o], albedo, yerr=error, fmt=".-", ms=3, color=f"C{k % 10}", label=labels[k])
        ax.set(xlabel="theta_i, mean over the cell (deg)", ylabel="directional albedo", title="albedo vs theta_i")
        ax.legend(fontsize=7)

    def albedo_sweep(fig, ax):
        seen = set()
        for m, theta in enumerate(THETAS):
            cells = tuple(nearest_cell(t, theta) for t in tables)
            spans = tuple(
                tuple(np.round([a[i] for a in t.incident.theta_spread()[1:]], 6))
                for t, i in zip(tables, cells, strict=True)
            )
            if spans in seen:  # one ring of cells (the same extent in theta) for two incidences: shown once
                continue
            seen.add(spans)
            albedo = at(theta, lambda t, i, c: t.albedo()[i, c])
            error = at(theta, lambda t, i, c: t.albedo_stderr(t.default_error())[i, c])
            shown = incident_thetas(tables[0])[0][cells[0]]
            draw(ax, albedo, error, color=f"C{m}", label=f"theta_i {shown:.1f}")
        ax.set(ylabel="directional albedo", title="albedo at fixed incidence (cells nearest 0, 30, 60, 80 deg)")

    def width(fig, ax):
        moments = np.array([lobe_moments(t, c)[:2] for t, c in zip(tables, channels, strict=True)])
        draw(ax, moments[:, 0], color="C0", label="lobe alpha_u")
        draw(ax, moments[:, 1], marker="s", color="C1", label="lobe alpha_v", mfc="none")
        alphas = [flat(tomllib.loads(t.scene)).get("surface.alpha") for t in tables]
        if all(isinstance(a, int | float) for a in alphas):
            beckmann = [_beckmann_width(t, a) for t, a in zip(tables, alphas, strict=True)]
            draw(ax, np.array(beckmann), marker="", color="k", label="Beckmann-Smith, the scene's alpha", lw=0.8)
        ax.set(ylabel="Beckmann alpha of the lobe", title="lobe width at the cell nearest the pole (no error bar)")

    def lost(fig, ax):
        for m, term in enumerate(LOST):
            if not any(term in t.energy for t in tables):
                continue
            share = at(60.0, lambda t, i, c, term=term: t.energy[term][i, c] if term in t.energy else np.nan)
            draw(
                ax, share, at(60.0, lambda t, i, c, term=term: _energy_error(t, term, i, c)), color=f"C{m}", label=term
            )
        ax.set(ylabel="share of the incident power", title="energy not reflected, at the cell nearest 60 deg")

    def lobes(fig, ax):
        for k, (t, c) in enumerate(zip(tables, channels, strict=True)):
            where, f, s = slice_values(t, nearest_cell(t, 0.0), "in", c)
            ax.errorbar(where, f, yerr=s, fmt=".-", ms=3, lw=0.8, color=f"C{k % 10}", label=labels[k])
        ax.set(xlabel="signed theta_o, plane of incidence (deg, +: forward)", ylabel="f_r (1/sr)", xlim=(-90, 90))
        ax.set(yscale="log", title="in-plane lobe at the cell nearest the pole (+- Monte Carlo)")
        ax.legend(fontsize=7)

    def cost(fig, ax):
        seconds = np.array([t.stats["seconds"].sum() for t in tables])
        error = np.array([np.nanmax(t.relative_error()[:, c]) for t, c in zip(tables, channels, strict=True)])
        draw(ax, seconds, color="k", label="seconds of tracing")
        draw(ax, 100 * error, marker="s", color="C3", label="largest Monte Carlo error (%)", mfc="none")
        ax.set(ylabel="seconds (summed over cells); error (%)", title="cost and Monte Carlo error")

    return [Panel(p) for p in (albedo_curves, albedo_sweep, width, lost, lobes, cost)]


def _beckmann_width(table: BRDFTable, alpha: float) -> float:
    """sqrt(alpha_u alpha_v) of :func:`lobe_moments` on a Beckmann-Smith lobe of ``alpha`` at the table's pole
    cell: the model averaged over the incident cell (its midpoint nodes), at the outgoing cells' centres."""
    model = build("beckmann", {"alpha": float(alpha)})
    i = pole_cell(table)
    try:
        wi = table.incident.quadrature(8)[i]
    except NotImplementedError:  # a collimated direction
        wi = table.incident.centers[i][None]
    wo = table.outgoing_cells(i).centers
    row = np.mean([model.eval(np.broadcast_to(w, wo.shape), wo) for w in wi], axis=0)
    u, v, _ = lobe_moments(table, values=row)
    return float(np.sqrt(u * v))


def _energy_error(table: BRDFTable, term: str, cell: int, channel: int) -> float:
    error = energy_error(table, term)
    return np.nan if error is None else float(error[cell, channel])


def sweep_html(tables: list[BRDFTable], names: list[str], channels: list[int], title: str) -> str:
    """The page over ``tables`` (named ``names``; channel ``channels[k]`` of each)."""
    for name, t in zip(names, tables, strict=True):
        if not t.stats["done"].any():
            raise GonioError(f"{name} has no finished incident cell (an interrupted run: finish it with --resume)")
    keys = swept(tables)
    axis = sweep_axis(keys, len(tables))
    parts = [f"<h1>{html.escape(title)}</h1>"]
    varied = ", ".join(keys) if keys else "nothing: the tables' scenes are the same"
    parts.append(f"<p>{len(tables)} tables; the scenes differ in <span id='swept'>{html.escape(varied)}</span>.</p>")
    incomplete = [n for n, t in zip(names, tables, strict=True) if not t.complete]
    if incomplete:
        parts.append(f"<p class='warning' id='incomplete'>Incomplete tables: {html.escape(', '.join(incomplete))}.</p>")
    said: dict[str, list[str]] = {}  # each warning once, with the tables it is of
    for name, t in zip(names, tables, strict=True):
        for w in t.warnings:
            said.setdefault(w, []).append(Path(name).name)
    if said:
        items = "".join(f"<li>{html.escape(w)} ({html.escape(', '.join(of))})</li>" for w, of in said.items())
        parts.append(f"<h2>Warnings</h2><ul class='warning'>{items}</ul>")
    parts.append("<h2>Against the sweep</h2>")
    parts.append(
        "<p class='note'>Error bars: of the albedo, each table's surface error where it has one (the material's), "
        "else its Monte Carlo error; of the energy not reflected, the surface error (none where the table has "
        "none); of the lobes, the Monte Carlo error. The lobe width is the Beckmann alpha of the second moments of "
        "the reflected energy's half-vector slopes at the cell nearest the pole, beside the same moment of a "
        "Beckmann-Smith lobe of the scene's alpha on the same cells (the moment saturates for wide lobes: alpha 0.8 "
        "measures about 0.54); its own error is not estimated. theta_i: the cell's cos-weighted mean.</p>"
    )
    parts.append(panel_images(sweep_panels(tables, channels, axis), "sweep"))
    parts.append("<h2>The tables</h2>" + _table_rows(tables, names, keys, channels))
    parts.append("<h2>The first scene</h2><pre>" + html.escape(tables[0].scene) + "</pre>")
    return page(title, parts)


def _table_rows(tables, names, keys, channels) -> str:
    rows = []
    for k, (name, t, c) in enumerate(zip(names, tables, channels, strict=True)):
        done = t.stats["done"].astype(bool)
        albedo = t.albedo()[done, c]
        alpha_u, alpha_v, _ = lobe_moments(t, c)
        surface = np.nanmax(t.relative_error(error="surface")[:, c]) if t.has_surface_error else np.nan
        rows.append(
            [
                k + 1,
                Path(name).name,
                ", ".join(f"{key} = {v[k]}" for key, v in keys.items()),
                f"{albedo.min():.4f} - {albedo.max():.4f}",
                f"{alpha_u:.3f} x {alpha_v:.3f}",
                f"{np.nanmax(t.relative_error()[:, c]):.2%}",
                "n/a" if np.isnan(surface) else f"{surface:.2%}",
                f"{int(t.stats['rays'].sum()):,}",
                f"{t.stats['seconds'].sum():.2f}",
            ]
        )
    header = [
        "point",
        "table",
        "swept keys",
        "albedo",
        "lobe alpha",
        "rel. err. (MC)",
        "rel. err. (surface)",
        "rays",
        "seconds",
    ]
    return rows_html(header, rows)
