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
from .table import BREAKDOWNS, BRDFTable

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
    mean, lo, hi = (np.degrees(a)[done] for a in table.incident.theta_spread())
    cells, spans = [], set()
    for theta in (0.0, 30.0, 60.0, 80.0):
        k = int(np.argmin(np.abs(mean - theta) + 1e-6 * np.abs(table.incident.phi_center[done])))
        span = (round(lo[k], 6), round(hi[k], 6))
        if span not in spans:  # two targets in one ring of cells (the same extent in theta) show it once
            spans.add(span)
            cells.append(int(done[k]))
    return cells


def theta_text(table: BRDFTable, cell: int) -> str:
    """An incident cell's theta as a reader needs it: its cos-weighted mean and its extent (deg)."""
    mean, lo, hi = (np.degrees(a[cell]) for a in table.incident.theta_spread())
    return f"{mean:.1f}" if hi - lo < 1e-6 else f"{mean:.1f} ({lo:.1f}-{hi:.1f})"


def energy_error(table: BRDFTable, term: str) -> np.ndarray | None:
    """The surface error of one energy term, ``(n_in, n_channels)``; None where the table holds none.

    (The tables hold no Monte Carlo error of the energy shares.)
    """
    error = table.energy_stderr_surface.get(term)
    return error if error is not None and np.ndim(error) == 2 else None


def energy_panels(table: BRDFTable, channel: int = 0) -> list:
    """The energy books against theta_i (every term with its surface error bars), and the albedo by bounce."""
    from .plot import Panel, incident_thetas

    done = table.stats["done"].astype(bool)
    theta = incident_thetas(table)[0][done]
    order = np.argsort(theta)

    def books(fig, ax):
        for term, values in table.energy.items():
            if term in BREAKDOWNS:
                continue
            e = energy_error(table, term)
            v = values[done, channel][order]
            ax.errorbar(
                theta[order], v, yerr=None if e is None else e[done, channel][order], fmt=".-", ms=3, label=term
            )
        ax.set(xlabel="theta_i, mean over the cell (deg)", ylabel="share of the incident power", title="energy books")
        ax.legend(fontsize=7)

    def bounces(fig, ax):
        shares = table.energy["by_bounce"][done][:, :, channel][order]
        bottom = np.zeros(len(order))
        for k in range(shares.shape[1]):
            ax.fill_between(theta[order], bottom, bottom + shares[:, k], step="mid", alpha=0.7, label=f"bounce {k + 1}")
            bottom = bottom + shares[:, k]
        ax.set(xlabel="theta_i, mean over the cell (deg)", ylabel="reflected share", title="albedo by bounce")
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


def report_html(
    table: BRDFTable, title: str, comparison=None, channel: int = 0, incident=None, against: str | None = None
) -> str:
    """The page of ``table`` (and of its ``comparison`` with a model or table, if given); the lobes of the
    cells holding the directions ``incident`` (unit vectors), else those of :func:`chosen_cells`; ``against``
    names the model or table compared with."""
    from .plot import SPHERE_LIGHTS, albedo_panel, brdf_panels, sphere_panels  # matplotlib, only here

    done = table.stats["done"].astype(bool)
    n_in = table.incident.n
    parts = [f"<h1>{html.escape(title)}</h1>"]
    state = "complete" if table.complete else "incomplete (an interrupted run)"
    parts.append(
        f"<p>{table.incident.n} x {table.outgoing.n} cells ({table.incident.scheme} {table.incident.resolution} x "
        f"{table.outgoing.scheme} {table.outgoing.resolution}), channels: {', '.join(map(str, table.channels))} "
        f"(shown: {html.escape(str(table.channels[channel]))}); "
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
    parts.append("<h2>The material on a sphere</h2>")
    lights = ", ".join(f"{a:g}" for a in SPHERE_LIGHTS)
    reading = (
        "the RGL format's readers' reconstruction, as Mitsuba 3 draws its export"
        if table.lobe_layout
        else "interpolated linearly between cells"
    )
    parts.append(
        f"<p class='note'>A unit sphere seen from above under one directional light at {lights} deg from the view, "
        f"each pixel f cos(theta_i) from the table's point value ({reading}); the table's x axis runs left to "
        "right. With a model: its sphere, and the difference in units of its peak.</p>"
    )
    parts.append(panel_images(sphere_panels(table, comparison, channel), "the table on a sphere"))
    parts.append("<h2>Lobes</h2>")
    parts.append(
        "<p class='note'>The outgoing hemisphere of each incident cell, its relative Monte Carlo error (or the model "
        "and the difference), the in-plane lobe f cos(theta_o), and slices in and across the plane of incidence "
        "with both error bars (black: Monte Carlo, this surface; grey: the surface error, the material). A cell's "
        "theta is its cos-weighted mean, with its extent.</p>"
    )
    for cell in chosen_cells(table, directions=incident):
        phi = np.degrees(table.incident.phi_center[cell])
        parts.append(f"<h3>Incident cell {cell}: theta {theta_text(table, cell)}, phi {phi:.1f} deg</h3>")
        parts.append(panel_images(brdf_panels(table, cell, comparison, channel, False), f"incident cell {cell}"))
    if comparison is not None:
        parts.append(_comparison_section(table, comparison, against or "the comparison"))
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


def _comparison_section(table: BRDFTable, c, against: str) -> str:
    """The comparison: how far apart, against the table's own errors of both kinds, and per incident cell."""
    o = c.overall
    what = "model" if hasattr(c.model, "eval") else "other table"
    floors = f"Monte Carlo {o['noise_l2']:.4g}"
    if o.get("surface_l2") is not None:
        both = float(np.hypot(o["noise_l2"], o["surface_l2"]))
        floors += f", the surface's own part {o['surface_l2']:.4g}, both {both:.4g}"
    kinds = [c] + (
        [c.in_units_of(table, "mc" if c.error == "surface" else "surface")] if table.has_surface_error else []
    )
    chi2 = "; ".join(
        f"in units of the {ERROR_WORDS[k.error]}: "
        + (f"<span id='chi2'>{k.overall['chi2_per_dof']:.4g}</span>" if k is c else f"{k.overall['chi2_per_dof']:.4g}")
        for k in kinds
    )
    dof = o["dof"]
    meaning = (
        f"For a {what} that describes this very surface, chi2/dof in units of the Monte Carlo error is 1 within "
        f"+-{np.sqrt(2 / dof) if dof else np.nan:.3f} (sqrt(2/dof): its bins' errors are independent); the surface "
        "error asks whether it describes the material, but the surface errors of neighbouring bins are correlated "
        "(they share the surface), so in those units chi2/dof is a guide, not a test"
        + ("" if what == "model" else ". Both tables' errors are added where the other table has them")
    )
    rows = [
        [
            i,
            theta_text(table, i),
            f"{c.relative_l2[i]:.4f}",
            f"{c.albedo_table[i]:.4f} +- {c.albedo_stderr[i]:.1e}",
            f"{c.albedo_model[i]:.4f}",
            f"{c.chi2[i] / c.dof[i]:.3g}" if c.dof[i] else "n/a",
        ]
        for i in np.flatnonzero(c.mask.any(axis=1))
    ]
    return (
        f"<h2>Against the {what}</h2><p>{html.escape(against)}.</p>"
        f"<p>Relative L2 difference <span id='relative-l2'>{o['relative_l2']:.4g}</span> over {o['bins']:,} bins; "
        f"the table's own errors alone would give: {floors}. chi2/dof over the {dof:,} bins that at least 20 rays "
        f"reached: {chi2}. {html.escape(meaning)}.</p>"
        + rows_html(
            ["cell", "theta_i", "rel. L2", f"albedo table (+- {c.error})", f"albedo {what}", f"chi2/dof ({c.error})"],
            rows,
        )
    )


ERROR_WORDS = {"mc": "Monte Carlo error (this surface)", "surface": "surface error (the material)"}
OUTLIER = 10.0  # a cell slower than this many times the median cell is named


def _accuracy_section(table: BRDFTable, channel: int) -> str:
    """Rays, segments, seconds and errors per cell; what halving the errors would take; closure, reciprocity."""
    done = table.stats["done"].astype(bool)
    rays, segments, seconds = (table.stats[k][done] for k in ("rays", "segments", "seconds"))
    rel_mc = table.relative_error()[:, channel]
    rel_s = (
        table.relative_error(error="surface")[:, channel] if table.has_surface_error else np.full(len(rel_mc), np.nan)
    )
    total = float(seconds.sum())
    median = float(np.median(seconds))
    slow = np.flatnonzero(done)[seconds > OUTLIER * median]
    typical = float(np.where(seconds > OUTLIER * median, median, seconds).sum())
    rows = [
        [
            i,
            theta_text(table, i),
            f"{int(table.stats['rays'][i]):,}",
            f"{int(table.stats['segments'][i]):,}",
            f"{table.stats['seconds'][i]:.2f}",
            f"{rel_mc[i]:.2%}",
            "n/a" if np.isnan(rel_s[i]) else f"{rel_s[i]:.2%}",
        ]
        for i in np.flatnonzero(done)
    ]
    text = [
        f"{int(rays.sum()):,} primary rays, {int(segments.sum()):,} Embree segments, "
        f"<span id='seconds'>{total:.2f}</span> s of tracing summed over cells (thread-seconds: on T threads the "
        "run took about 1/T of it).",
        "The relative errors are those of the worst bin among the bins holding 90% of each cell's reflected "
        f"energy. The largest Monte Carlo one: <span id='max-mc'>{np.nanmax(rel_mc[done]):.2%}</span>; halving it "
        f"takes four times the rays, about {3 * typical:,.1f} thread-seconds more.",
    ]
    if len(slow):
        text.append(
            f"Cells {', '.join(map(str, slow))} took over {OUTLIER:g} times the median cell ({median:.3f} s), and are "
            "counted at the median in that estimate (on the first run after an install, older tables counted numba's "
            "compiling in the first cell of each thread)."
        )
    text.append(_surface_advice(table, rel_s[done], channel))
    text.append(_checks(table, channel))
    return (
        "<h2>Accuracy and cost</h2><p>"
        + " ".join(t for t in text if t)
        + "</p>"
        + rows_html(["cell", "theta_i", "rays", "segments", "seconds", "rel. err. (MC)", "rel. err. (surface)"], rows)
    )


def _surface_advice(table: BRDFTable, rel_s: np.ndarray, channel: int) -> str:
    """What the surface error is, and what would halve the part of it more rays cannot lower."""
    if not table.has_surface_error:
        return ""
    from .realisations import MEASURED, RANDOM

    surface = tomllib.loads(table.scene).get("surface", {}) if table.scene else {}
    generator = surface.get("generator")
    if generator not in RANDOM and generator not in MEASURED:  # deterministic: the surface error is the MC one
        return f"The surface is deterministic ({generator}): its surface error is its Monte Carlo error."
    done = table.stats["done"].astype(bool)
    part = relative_error(table.brdf, table.surface_part(), table.P_out)[done, channel]
    how = (
        f"surface.realisations = {4 * int(surface.get('realisations', 1))}"
        if generator in RANDOM
        else "a measured patch of four times the area"
    )
    return (
        f"The largest surface error (the material's) is {np.nanmax(rel_s):.2%}, and of the surface's own part of it "
        f"(the Monte Carlo part taken out) {np.nanmax(part):.2%}: more rays do not lower that part; four times "
        f"the surface halves it ({how})."
    )


def _checks(table: BRDFTable, channel: int) -> str:
    """Energy closure, the rays nobody could follow, and reciprocity where both sides have the same cells."""
    done = table.stats["done"].astype(bool)
    closure = float(np.abs(table.energy_closure()[done, channel]).max())
    unresolved = float(table.energy["unresolved"][done, channel].max())
    text = f"Energy books: max |sum of the terms - 1| = {closure:.1e}, largest unresolved share {unresolved:.1e}."
    if table.incident.same_as(table.outgoing) and table.complete:
        r = table.reciprocity_error()
        text += (
            f" Reciprocity f_ij = f_ji: chi2/dof {r.chi2 / r.dof if r.dof else np.nan:.3f} over {r.dof:,} pairs of "
            f"bins (Monte Carlo errors, p = {r.p_value:.2f}), relative difference {r.relative:.3g}."
        )
    return text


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
