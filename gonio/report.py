"""One page a person reads: a table's scene, energy, lobes, accuracy and cost, as self-contained HTML.

``gonio report TABLE [-o TABLE.html] [--model NAME ...]``. Everything is in
the one file: the figures are PNG images embedded as data (base64), the
style sheet is inline, nothing is fetched from anywhere, and the layout
narrows to a phone's width. The numbers on the page are the table's own:
the energy books and the accuracy per incident cell, the rays and seconds it
cost, and what halving its Monte Carlo error would cost (four times the
rays, so about four times the tracing: the Monte Carlo error falls as one
over the square root of the rays; the surface error does not, it needs more
surface).
"""

from __future__ import annotations

import base64
import contextlib
import html
import io
import json
import tomllib

import numpy as np
from matplotlib.figure import Figure

from .errors import GonioError
from .estimate import relative_error
from .table import BRDFTable

STYLE = """
body { font-family: system-ui, sans-serif; margin: 0 auto; max-width: 70em; padding: 0.5em 1em; color: #222; }
h1 { font-size: 1.4em; } h2 { font-size: 1.15em; border-bottom: 1px solid #ccc; margin-top: 1.6em; }
img { max-width: 100%; height: auto; display: block; margin: 0.5em 0; }
.panels { display: flex; flex-wrap: wrap; gap: 0 0.5em; align-items: flex-start; }
.panels img { margin: 0.25em 0; }
pre { background: #f6f6f6; padding: 0.6em; overflow-x: auto; font-size: 0.85em; }
table { border-collapse: collapse; font-size: 0.85em; display: block; overflow-x: auto; }
td, th { border: 1px solid #ddd; padding: 0.2em 0.5em; text-align: right; white-space: nowrap; }
.warning { color: #a40; } .note { color: #555; }
"""


PANEL_SIZE = (4.6, 3.7)  # inches of one panel: 368 x 296 px at DPI, a phone's width
DPI = 80


def figure_data(fig: Figure) -> str:
    """A figure as a ``data:`` URI (PNG, base64)."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=DPI)
    return "data:image/png;base64," + base64.b64encode(buffer.getvalue()).decode("ascii")


def panel_images(panels: list, alt: str) -> str:
    """Each panel its own image, in a row that wraps: side by side on a desktop, one under another on a phone."""
    from .plot import panel_figure

    images = []
    for k, panel in enumerate(panels):  # all of one size: a wider one would shrink below a phone's legibility
        fig = panel_figure([type(panel)(panel.draw, panel.polar)], 1, PANEL_SIZE)
        for ax in fig.axes:  # a long title wraps inside the panel instead of leaving it
            ax.title.set(wrap=True, fontsize="medium")
        images.append(f"<img alt='{html.escape(alt)}, panel {k + 1}' src='{figure_data(fig)}'>")
    return "<div class='panels'>" + "".join(images) + "</div>"


def chosen_cells(table: BRDFTable, most: int = 6, directions=None) -> list[int]:
    """The incident cells drawn: those of ``directions`` (unit vectors toward the light) if given, else all of a
    small table's done cells, else those nearest theta 0, 30, 60, 80 deg."""
    done = np.flatnonzero(table.stats["done"])
    if directions:
        cells = list(dict.fromkeys(int(table.incident.cell_of(d)) for d in directions))
        missing = [c for c in cells if c not in done]
        if missing:
            raise GonioError(f"--incident: cell {missing[0]} is not in the table (an interrupted run: resume it)")
        return cells
    if len(done) <= most:
        return [int(i) for i in done]
    centres = table.incident.centers[done]
    cells = []
    for theta in (0.0, 30.0, 60.0, 80.0):
        t = np.radians(theta)
        target = np.array([np.sin(t), 0.0, np.cos(t)])
        cell = int(done[np.argmax(centres @ target)])
        if cell not in cells:
            cells.append(cell)
    return cells


def energy_error(table: BRDFTable, term: str) -> np.ndarray | None:
    """The surface error of one energy term, ``(n_in, n_channels)``; None where the table holds none.

    (The tables hold no Monte Carlo error of the energy shares.)
    """
    error = table.energy_stderr_surface.get(term)
    return error if error is not None and np.ndim(error) == 2 else None


def energy_panels(table: BRDFTable, channel: int = 0) -> list:
    """The energy books against theta_i (every term with its surface error bars), and the albedo by bounce."""
    from .plot import Panel

    done = table.stats["done"].astype(bool)
    theta = np.degrees(table.incident.theta_center)[done]
    order = np.argsort(theta)

    def books(fig, ax):
        for term, values in table.energy.items():
            if term == "by_bounce":
                continue
            e = energy_error(table, term)
            v = values[done, channel][order]
            ax.errorbar(
                theta[order], v, yerr=None if e is None else e[done, channel][order], fmt=".-", ms=3, label=term
            )
        ax.set(xlabel="theta_i of the incident cell (deg)", ylabel="share of the incident power", title="energy books")
        ax.legend(fontsize=7)

    def bounces(fig, ax):
        shares = table.energy["by_bounce"][done][:, :, channel][order]
        bottom = np.zeros(len(order))
        for k in range(shares.shape[1]):
            ax.fill_between(theta[order], bottom, bottom + shares[:, k], step="mid", alpha=0.7, label=f"bounce {k + 1}")
            bottom = bottom + shares[:, k]
        ax.set(xlabel="theta_i (deg)", ylabel="reflected share", title="albedo by bounce")
        if shares.shape[1] <= 8:
            ax.legend(fontsize=7)

    return [Panel(books), Panel(bounces)]


def rows_html(header: list[str], rows: list[list]) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in row) + "</tr>" for row in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


def _plan_lines(table: BRDFTable) -> list[str]:
    if not table.plan:
        return ["(no plan recorded: an older table)"]
    plan = json.loads(table.plan)
    return [f"{'on ' if s['on'] else 'off'}  {s['name']:20s} {s['detail']}" for s in plan.get("stages", [])]


def report_html(table: BRDFTable, title: str, comparison=None, channel: int = 0, incident=None) -> str:
    """The page of ``table`` (and of its ``comparison`` with a model or table, if given); the lobes of the
    cells holding the directions ``incident`` (unit vectors), else those of :func:`chosen_cells`."""
    from .plot import albedo_panel, brdf_panels  # matplotlib's pyplot-free figures, only here

    done = table.stats["done"].astype(bool)
    n_in = table.incident.n
    parts = [f"<h1>{html.escape(title)}</h1>"]
    state = "complete" if table.complete else "incomplete (an interrupted run)"
    parts.append(
        f"<p>{table.incident.n} x {table.outgoing.n} cells ({table.incident.scheme} {table.incident.resolution} x "
        f"{table.outgoing.scheme} {table.outgoing.resolution}), channels {', '.join(map(str, table.channels))}; "
        f"{state}: {int(done.sum())} of {n_in} incident cells. Written by gonio {html.escape(table.version)} on "
        f"{html.escape(table.created)}.</p>"
    )
    if not done.all():
        missing = ", ".join(str(i) for i in np.flatnonzero(~done))
        parts.append(f"<p class='warning' id='missing'>Incident cells not in the table: {missing}.</p>")
    parts.append("<h2>Scene and plan</h2><pre>" + html.escape(table.scene) + "</pre>")
    parts.append("<pre>" + html.escape("\n".join(_plan_lines(table))) + "</pre>")
    if table.warnings:
        items = "".join(f"<li>{html.escape(w)}</li>" for w in table.warnings)
        parts.append(f"<h2>Warnings</h2><ul class='warning'>{items}</ul>")
    parts.append(_surface_section(table))
    parts.append("<h2>Energy against incidence</h2>")
    parts.append(
        "<p class='note'>Error bars of the energy books: the surface error (the material's), where the table has "
        "one; of the albedo: the Monte Carlo error.</p>"
    )
    panels = [*energy_panels(table, channel), albedo_panel(table, comparison, channel)]
    parts.append(panel_images(panels, "energy books and albedo"))
    parts.append("<h2>Lobes</h2>")
    parts.append(
        "<p class='note'>The outgoing hemisphere of each incident cell, its relative error (or the model and the "
        "difference), the in-plane lobe, and in-plane and cross-plane slices with error bars.</p>"
    )
    for cell in chosen_cells(table, directions=incident):
        theta, phi = np.degrees(table.incident.theta_center[cell]), np.degrees(table.incident.phi_center[cell])
        parts.append(f"<h3>Incident cell {cell}: theta {theta:.1f}, phi {phi:.1f} deg</h3>")
        parts.append(panel_images(brdf_panels(table, cell, comparison, channel, False), f"incident cell {cell}"))
    if comparison is not None:
        parts.append(_comparison_section(table, comparison))
    parts.append(_accuracy_section(table, channel))
    return page(title, parts)


def page(title: str, parts: list[str]) -> str:
    """A whole HTML document: ``parts`` in its body, the style inline, sized for the device's width."""
    body = "\n".join(parts)
    return (
        "<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
        "<meta name='viewport' content='width=device-width, initial-scale=1'>"
        f"<title>{html.escape(title)}</title><style>{STYLE}</style></head>\n<body>\n{body}\n</body></html>\n"
    )


def _comparison_section(table: BRDFTable, c) -> str:
    o = c.overall
    model = hasattr(c.model, "eval")
    what = "model" if model else "other table"
    error = (
        "the surface error (the material's): whether it describes the material"
        if c.error == "surface"
        else "the Monte Carlo error: whether it describes this very surface"
    )
    meaning = (
        f"chi2/dof near 1 means the {what} is within the table's errors, well above 1 that the difference is real; "
        f"in units of {error}" + ("" if model else ", both tables' errors added where the other has them")
    )
    rows = [
        [
            i,
            f"{np.degrees(table.incident.theta_center[i]):.1f}",
            f"{c.relative_l2[i]:.4f}",
            f"{c.albedo_table[i]:.4f}",
            f"{c.albedo_model[i]:.4f}",
            f"{c.chi2[i] / c.dof[i]:.3g}" if c.dof[i] else "n/a",
        ]
        for i in np.flatnonzero(c.mask.any(axis=1))
    ]
    name = c.model if isinstance(c.model, str) else type(c.model).__name__
    return (
        f"<h2>Against the {what}</h2><p>{html.escape(name)}: relative L2 <span id='relative-l2'>"
        f"{o['relative_l2']:.4g}</span> over {o['bins']:,} bins (the table's own noise alone gives "
        f"{o['noise_l2']:.4g}); chi2/dof <span id='chi2'>{o['chi2_per_dof']:.4g}</span>: {html.escape(meaning)}.</p>"
        + rows_html(["cell", "theta_i", "rel. L2", "albedo table", f"albedo {what}", "chi2/dof"], rows)
    )


def _accuracy_section(table: BRDFTable, channel: int) -> str:
    done = table.stats["done"].astype(bool)
    rays, segments, seconds = (table.stats[k][done] for k in ("rays", "segments", "seconds"))
    rel_mc = table.relative_error()[:, channel]
    rel_s = (
        table.relative_error(error="surface")[:, channel] if table.has_surface_error else np.full(len(rel_mc), np.nan)
    )
    total = float(seconds.sum())
    rows = [
        [
            i,
            f"{np.degrees(table.incident.theta_center[i]):.1f}",
            f"{int(table.stats['rays'][i]):,}",
            f"{int(table.stats['segments'][i]):,}",
            f"{table.stats['seconds'][i]:.2f}",
            f"{rel_mc[i]:.2%}",
            "n/a" if np.isnan(rel_s[i]) else f"{rel_s[i]:.2%}",
        ]
        for i in np.flatnonzero(done)
    ]
    surface = ""
    if table.has_surface_error:
        part = relative_error(table.brdf, table.surface_part(), table.outgoing.projected_solid_angle)[done, channel]
        n = _realisations(table)
        more = f"surface.realisations = {4 * n}" if n else "four times the surface"
        surface = (
            f" The surface error (the material's) is at most {np.nanmax(rel_s[done]):.2%}, and the surface's own "
            f"part of it (the Monte Carlo part taken out) at most {np.nanmax(part):.2%}: more rays do not lower "
            f"that part; four times the surface halves it ({more})."
        )
    return (
        "<h2>Accuracy and cost</h2>"
        f"<p>{int(rays.sum()):,} primary rays, {int(segments.sum()):,} segments, "
        f"<span id='seconds'>{total:.2f}</span> s of tracing summed over cells. "
        "Largest Monte Carlo error over the bright bins: "
        f"<span id='max-mc'>{np.nanmax(rel_mc[done]):.2%}</span>. Halving it takes four times the rays: about "
        f"{3 * total:,.0f} s more.{surface}</p>"
        + rows_html(["cell", "theta_i", "rays", "segments", "seconds", "rel. err. (MC)", "rel. err. (surface)"], rows)
    )


def _realisations(table: BRDFTable) -> int | None:
    """``surface.realisations`` of the table's scene (None if its scene cannot be read)."""
    try:
        return int(tomllib.loads(table.scene)["surface"].get("realisations", 1))
    except (tomllib.TOMLDecodeError, KeyError, TypeError, ValueError):
        return None


SURFACE_RAYS = 5000  # rays per viewing direction for the surface's traced masking G1


def _surface_section(table: BRDFTable) -> str:
    """The surface the table was traced on, rebuilt from its scene: statistics, D and G1 against the models."""
    from .mesh import build_tile
    from .plot import surface_panels
    from .scene import Scene
    from .summary import print_surface
    from .surface import analyse

    try:
        scene = Scene.from_toml_text(table.scene)
        heightfield = scene.heightfield()
    except Exception as err:
        return f"<h2>Surface</h2><p class='note'>The surface cannot be rebuilt here: {html.escape(str(err))}.</p>"
    tile = build_tile(heightfield)
    report = analyse(heightfield, rays=SURFACE_RAYS, tile=tile)
    text = io.StringIO()
    with contextlib.redirect_stdout(text):  # what gonio surface stats prints
        print_surface(report, f"{scene.surface['generator']} (realisation 0)")
    return (
        "<h2>Surface</h2><p class='note'>Measured on the mesh the rays saw (realisation 0); masking traced with "
        f"{SURFACE_RAYS:,} rays per direction.</p>"
        + f"<pre>{html.escape(text.getvalue())}</pre>"
        + panel_images(surface_panels(heightfield, tile, report), "surface")
    )
