"""What a render-ready table costs: its point values and Mitsuba's render of it, against the truth, against time.

A Gaussian surface of Beckmann alpha 0.3 (256 x 256, 8 samples per
correlation length, F = 1, single scattering), whose BRDF is Beckmann-Smith
alpha 0.3 within about 1% (scripts/smith_validation.py), simulated on

- the rgl layout, isotropic (``[incident] scheme = "rgl"``, 25 elevations,
  ``[receiver] scheme = "rgl"``, 33 x 33 samples following each lobe, its
  mirror halves folded), and on the old layouts:
- the default Shirley-Chiu 8 x 8 incident x 32 x 32 outgoing cells (full);
- isotropic rings of incidence, uniform 45 x 1 incident x 90 x 180 outgoing,

over rays per incident cell or node x realisations of the surface, each
point traced once and its wall time measured. Every table is judged the way
its users meet it:

- **point values**: ``BRDFTable.eval`` (its default reading: the RGL
  readers' reconstruction on the rgl layout, the cell's value on the
  others; the old layouts also with ``"linear"``) at outgoing directions
  drawn by projected solid angle (theta_o <= 85 deg, where f cos(theta_o)
  carries the light) and incident azimuths at random, at theta_i 0, 30, 45
  and 60 deg, against Beckmann-Smith: a relative L2 error, the largest of the
  four;
- **render**: the table exported to RGL (``gonio export --format rgl``) and
  drawn by Mitsuba 3 (``scalar_rgb``) as a sphere under one directional
  light at 0, 50 and 75 deg from the view (:func:`gonio.renderers.mitsuba_sphere`,
  160 x 160, 64 samples per pixel), against Mitsuba's own
  ``roughconductor`` (Beckmann alpha 0.3, ``material = "none"``): relative
  L2 over the lit pixels, the largest of the three.

The cheapest point that reaches 5%, 2% and 1% on both is picked out. Then
three tables with no grid: the anisotropic Gaussian alpha 0.15 x 0.4 on the
full rgl layout (8 realisations, 500k rays per node) against
``roughconductor`` with ``alpha_u`` 0.15, ``alpha_v`` 0.4; brushed grooves
(the brushed_aluminium preset, 2 bounces) on it, which no model describes:
their render, and Mitsuba's albedo by its own sampling against the
table's; and the default scene's worst surface error among its lobe's bins
(the bins holding 90% of each cell's energy) at equal total rays on the old
layout and the new one.

    python scripts/render_accuracy.py [--quick]

Writes outputs/studies/render_accuracy.{csv,md,png} and the spheres as
render_accuracy_*.png. Tables are kept in outputs/studies/ and reused.
"""

from __future__ import annotations

import argparse
import json
import time
import warnings

import numpy as np
from _study import OUT, markdown_table, publish
from matplotlib.figure import Figure

import gonio
from gonio import models
from gonio.plot import save
from gonio.renderers import mitsuba_sphere, relative_l2
from gonio.run import SurfaceWarning

ALPHA = 0.3
THETAS = (0.0, 30.0, 45.0, 60.0)
LIGHTS = (0.0, 50.0, 75.0)
TARGETS = (0.05, 0.02, 0.01)
SURFACE = {"generator": "gaussian", "resolution": 256, "correlation_length": 1 / 32, "alpha": ALPHA, "seed": 0}
LAYOUTS = {  # name -> the scene's cells
    "rgl": {
        "incident": {"scheme": "rgl"},
        "receiver": {"scheme": "rgl"},
        "effects": {"symmetry": "isotropic"},
    },
    "shirley-chiu 8 x 32": {"incident": {"resolution": 8}, "receiver": {"resolution": 32}},
    "rings 45 x 1, uniform 90 x 180": {
        "incident": {"scheme": "uniform", "resolution": [45, 1]},
        "receiver": {"scheme": "uniform", "resolution": [90, 180]},
        "effects": {"symmetry": "isotropic"},
    },
}
GRID = {  # name -> (rays per incident cell, realisations) of the grid
    "rgl": [(250_000, 4), (1_000_000, 4), (1_000_000, 16), (4_000_000, 16)],
    "shirley-chiu 8 x 32": [(100_000, 1), (400_000, 4), (1_600_000, 16)],
    "rings 45 x 1, uniform 90 x 180": [(400_000, 4), (1_600_000, 16)],
}
QUICK = {
    "rgl": [(250_000, 4), (1_000_000, 16)],
    "shirley-chiu 8 x 32": [(100_000, 1)],
    "rings 45 x 1, uniform 90 x 180": [],
}
TIMES = OUT / "render_accuracy_times.json"  # wall times of the kept tables: a table read again was not timed


def truth() -> models.MicrofacetBRDF:
    return models.MicrofacetBRDF(models.Beckmann(ALPHA, ALPHA))


def simulate(name: str, raw: dict) -> tuple[gonio.BRDFTable, float]:
    """The table of ``raw``, kept in outputs/studies/<name>.h5, and the wall time its run took."""
    OUT.mkdir(parents=True, exist_ok=True)
    times = json.loads(TIMES.read_text()) if TIMES.exists() else {}
    path, scene = OUT / f"{name}.h5", gonio.Scene.from_dict(raw)
    if path.exists() and name in times:
        table = gonio.BRDFTable.load(path)
        if table.scene == scene.to_toml() and table.complete:
            return table, times[name]
    began = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SurfaceWarning)
        table = gonio.simulate(scene, progress=True)
    seconds = time.perf_counter() - began
    table.save(path, overwrite=True)
    times[name] = seconds
    TIMES.write_text(json.dumps(times, indent=1))
    return table, seconds


def point_error(table: gonio.BRDFTable, model, interpolation=None, n: int = 40_000, seed: int = 1) -> list[float]:
    """Relative L2 of ``table.eval`` against ``model`` at each of :data:`THETAS`: random incident azimuths,
    outgoing directions by projected solid angle with theta_o <= 85 deg."""
    rng = np.random.default_rng(seed)
    out = []
    for theta in THETAS:
        phi = rng.uniform(0, 2 * np.pi, n)
        t = np.radians(theta)
        wi = np.stack([np.sin(t) * np.cos(phi), np.sin(t) * np.sin(phi), np.full(n, np.cos(t))], -1)
        u = rng.random((n, 2))
        r, p = np.sqrt(u[:, 0]), 2 * np.pi * u[:, 1]
        wo = np.stack([r * np.cos(p), r * np.sin(p), np.sqrt(1 - u[:, 0])], -1)
        keep = wo[:, 2] > np.cos(np.radians(85))
        f, g = table.eval(wi[keep], wo[keep], interpolation)[:, 0], model.eval(wi[keep], wo[keep])
        out.append(float(np.sqrt(np.sum((f - g) ** 2) / np.sum(g**2))))
    return out


def renders(table: gonio.BRDFTable, name: str, reference: dict, keep: bool = False) -> list[float]:
    """Mitsuba's sphere of the table's RGL export against ``reference`` under each light (relative L2)."""
    path = gonio.export(table, OUT / f"{name}.bsdf", "rgl", overwrite=True).path
    out, images = [], []
    for light in LIGHTS:
        mine = mitsuba_sphere({"type": "measured", "filename": str(path)}, light)
        theirs = mitsuba_sphere(reference, light)
        out.append(relative_l2(mine, theirs))
        images.append((light, mine, theirs))
    if keep:
        _spheres(images, name, out)
    return out


def _spheres(images, name: str, errors: list[float]) -> None:
    """The table's spheres, the reference's and their difference (in units of the reference's peak)."""
    fig = Figure(figsize=(9, 3 * len(images)), layout="constrained")
    axes = fig.subplots(len(images), 3)
    for row, ((light, mine, theirs), error) in enumerate(zip(images, errors, strict=True)):
        peak = theirs[..., 0].max()
        for col, (image, title, kw) in enumerate(
            (
                (mine[..., 0] / peak, f"table, light at {light:g} deg", {"cmap": "gray", "vmin": 0, "vmax": 1}),
                (theirs[..., 0] / peak, "reference", {"cmap": "gray", "vmin": 0, "vmax": 1}),
                (
                    (mine - theirs)[..., 0] / peak,
                    f"difference (rel. L2 {error:.2%})",
                    {"cmap": "RdBu_r", "vmin": -0.05, "vmax": 0.05},
                ),
            )
        ):
            axes[row, col].imshow(image, **kw)
            axes[row, col].set_title(title, fontsize=9)
            axes[row, col].axis("off")
    save(fig, OUT / f"{name}.png")


def grid_rows(grid: dict) -> list[dict]:
    reference = {"type": "roughconductor", "distribution": "beckmann", "alpha": ALPHA, "material": "none"}
    rows = []
    for layout, points in grid.items():
        for rays, realisations in points:
            name = f"render_accuracy_{layout.split()[0].replace('-', '')}_{rays}_{realisations}"
            raw = {"surface": SURFACE | {"realisations": realisations}, **LAYOUTS[layout]}
            raw["simulation"] = {"rays_per_cell": rays}
            table, seconds = simulate(name, raw)
            best = layout == "rgl" and (rays, realisations) == max(points)
            render = renders(table, name, reference, keep=best or (rays, realisations) == max(points))
            point = point_error(table, truth())
            row = {
                "layout": layout,
                "rays_per_cell": rays,
                "realisations": realisations,
                "incident_cells": table.incident.n,
                "outgoing_cells": table.outgoing.n,
                "seconds": round(seconds, 1),
                "raw_rays_millions": round(float(table.stats["rays"].sum()) / 1e6, 1),
                "eval_error": round(max(point), 4),
                **{f"eval_{t:g}": round(e, 4) for t, e in zip(THETAS, point, strict=True)},
                "render_error": round(max(render), 4),
                **{f"render_{a:g}": round(e, 4) for a, e in zip(LIGHTS, render, strict=True)},
            }
            linear = max(point_error(table, truth(), "linear")) if layout != "rgl" else None  # rgl: eval is that
            row["eval_error_linear"] = None if linear is None else round(linear, 4)
            rows.append(row)
            print(row, flush=True)
    return rows


def anisotropic(quick: bool) -> dict:
    raw = {
        "surface": {"generator": "gaussian", "resolution": 512, "correlation_length": 0.025, "alpha": [0.15, 0.4]}
        | {"seed": 0, "realisations": 2 if quick else 8},
        "incident": {"scheme": "rgl"},
        "receiver": {"scheme": "rgl"},
        "simulation": {"rays_per_cell": 100_000 if quick else 500_000},
    }
    table, seconds = simulate("render_accuracy_anisotropic", raw)
    reference = {"type": "roughconductor", "distribution": "beckmann", "alpha_u": 0.15, "alpha_v": 0.4}
    render = renders(table, "render_accuracy_anisotropic", reference | {"material": "none"}, keep=True)
    point = point_error(table, models.MicrofacetBRDF(models.Beckmann(0.15, 0.4)))
    return {"seconds": round(seconds, 1), "render": [round(e, 4) for e in render], "eval": [round(e, 4) for e in point]}


def brushed(quick: bool) -> dict:
    """Brushed grooves on the full rgl layout: the render, and Mitsuba's sampled albedo against the table's."""
    import mitsuba as mi

    raw = gonio.Scene.from_toml(OUT.parents[1] / "heightfields" / "brushed_aluminium.toml").to_dict()
    raw["incident"], raw["receiver"] = {"scheme": "rgl"}, {"scheme": "rgl"}
    raw["simulation"]["rays_per_cell"] = 50_000 if quick else 400_000
    table, seconds = simulate("render_accuracy_brushed", raw)
    path = gonio.export(table, OUT / "render_accuracy_brushed.bsdf", "rgl", overwrite=True).path
    fig = Figure(figsize=(9, 3), layout="constrained")
    for ax, light in zip(fig.subplots(1, 3), LIGHTS, strict=True):
        image = mitsuba_sphere({"type": "measured", "filename": str(path)}, light)
        ax.imshow(image[..., 0] / image[..., 0].max(), cmap="gray")
        ax.set_title(f"brushed grooves, light at {light:g} deg", fontsize=9)
        ax.axis("off")
    save(fig, OUT / "render_accuracy_brushed.png")
    mi.set_variant("scalar_rgb")
    bsdf = mi.load_dict({"type": "measured", "filename": str(path)})
    rng, context, albedo = np.random.default_rng(3), mi.BSDFContext(), []
    for theta in (0.0, 30.0, 60.0):
        node = int(np.argmin(np.abs(table.incident.theta_center - np.radians(theta)) + table.incident.phi_center))
        wi = table.incident.centers[node]
        si = mi.SurfaceInteraction3f()
        si.wi = mi.Vector3f(*wi)
        weights = [
            bsdf.sample(context, si, float(rng.random()), mi.Point2f(*rng.random(2)))[1][0] for _ in range(40_000)
        ]
        albedo.append(
            {
                "theta_i": round(float(np.degrees(table.incident.theta_center[node])), 2),
                "mitsuba": round(float(np.mean(weights)), 4),
                "mitsuba_stderr": round(float(np.std(weights) / np.sqrt(len(weights))), 4),
                "table": round(float(table.albedo()[node, 0]), 4),
            }
        )
    return {"seconds": round(seconds, 1), "albedo": albedo}


def default_scene_at_equal_cost() -> list[dict]:
    """The default scene's worst lobe-bin surface error and its render, on its own cells and on the rgl layout
    (full, and isotropic: its surface is) at equal total rays."""
    default = gonio.Scene.default().to_dict()
    total = 64 * default["simulation"]["rays_per_cell"]
    full, isotropic = json.loads(json.dumps(default)), json.loads(json.dumps(default))
    full["incident"], full["receiver"] = {"scheme": "rgl"}, {"scheme": "rgl"}
    full["simulation"]["rays_per_cell"] = total // 385
    isotropic["incident"], isotropic["receiver"] = {"scheme": "rgl"}, {"scheme": "rgl"}
    isotropic["effects"]["symmetry"] = "isotropic"
    isotropic["simulation"]["rays_per_cell"] = total // 25
    reference = {"type": "roughconductor", "distribution": "beckmann", "alpha": ALPHA, "material": "none"}
    rows = []
    for name, raw, what in (
        ("old", default, "shirley-chiu 8 x 32 (the default)"),
        ("rgl", full, "rgl, 25 x 17 nodes x 33 x 33"),
        ("rgl_isotropic", isotropic, "rgl, isotropic, 25 nodes x 33 x 17"),
    ):
        table, seconds = simulate(f"render_accuracy_default_{name}", raw)
        worst = table.relative_error(error="surface")[:, 0]
        render = renders(table, f"render_accuracy_default_{name}", reference)
        rows.append(
            {
                "layout": what,
                "rays": int(table.stats["rays"].sum()),
                "bins": table.incident.n * table.outgoing.n,
                "seconds": round(seconds, 1),
                "worst_lobe_bin_surface_error": round(float(np.nanmax(worst)), 4),
                "median_over_cells": round(float(np.nanmedian(worst)), 4),
                "render": round(max(render), 4),
            }
        )
    return rows


def cheapest(rows: list[dict], target: float) -> dict | None:
    """The fastest grid point whose point values and render are both within ``target``."""
    ok = [r for r in rows if r["eval_error"] <= target and r["render_error"] <= target]
    return min(ok, key=lambda r: r["seconds"]) if ok else None


def _figure(rows: list[dict]) -> None:
    fig = Figure(figsize=(11, 4.5), layout="constrained")
    for ax, key, title in zip(
        fig.subplots(1, 2),
        ("eval_error", "render_error"),
        ("point values (eval) against Beckmann-Smith", "Mitsuba's sphere against roughconductor"),
        strict=True,
    ):
        for k, layout in enumerate(LAYOUTS):
            mine = sorted((r for r in rows if r["layout"] == layout), key=lambda r: r["seconds"])
            if mine:
                ax.plot([r["seconds"] for r in mine], [r[key] for r in mine], "o-", color=f"C{k}", label=layout)
        for target in TARGETS:
            ax.axhline(target, color="0.8", lw=0.8, ls=":")
        ax.set(xscale="log", yscale="log", xlabel="wall time of the run (s, 2 cores)", ylabel="relative L2 (largest)")
        ax.set_title(title, fontsize=10)
        ax.legend(fontsize=8)
    save(fig, OUT / "render_accuracy.png")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a smaller grid and small extras (a few minutes)")
    args = ap.parse_args()
    rows = grid_rows(QUICK if args.quick else GRID)
    _figure(rows)
    aniso, grooves, default = anisotropic(args.quick), brushed(args.quick), default_scene_at_equal_cost()
    columns = {
        "layout": lambda r: r["layout"],
        "rays/cell": lambda r: f"{r['rays_per_cell']:,}",
        "realisations": lambda r: r["realisations"],
        "cells": lambda r: f"{r['incident_cells']} x {r['outgoing_cells']}",
        "s": lambda r: r["seconds"],
        "eval (largest; linear)": lambda r: (
            f"{r['eval_error']:.2%}" + (f"; {r['eval_error_linear']:.2%}" if r["eval_error_linear"] is not None else "")
        ),
        "eval at 0/30/45/60": lambda r: " / ".join(f"{r[f'eval_{t:g}']:.1%}" for t in THETAS),
        "render (largest)": lambda r: f"{r['render_error']:.2%}",
        "render at 0/50/75": lambda r: " / ".join(f"{r[f'render_{a:g}']:.1%}" for a in LIGHTS),
    }
    best = []
    for target in TARGETS:
        row = cheapest(rows, target)
        how = "not reached on this grid"
        if row:
            how = f"{row['layout']}, {row['rays_per_cell']:,} rays x {row['realisations']} realisations"
            how += f", {row['seconds']} s"
        best.append(f"- {target:.0%}: {how}")
    summary = [
        "# What a render-ready table costs",
        "",
        "Gaussian alpha 0.3 (256^2, 8 samples per correlation length), F = 1, single scattering. Point values:",
        "relative L2 of eval against Beckmann-Smith at theta_i 0, 30, 45, 60 deg (random azimuths, outgoing by",
        "projected solid angle, theta_o <= 85 deg). Render: Mitsuba 3's sphere of the RGL export against its",
        "roughconductor (Beckmann 0.3, F = 1) under a light at 0, 50, 75 deg, relative L2 over the lit pixels.",
        "",
        markdown_table(rows, columns),
        "",
        "The cheapest way to each accuracy (point values and render both within it):",
        "",
        *best,
        "",
        "![error against time](render_accuracy.png)",
        "",
        "## Anisotropic Gaussian alpha 0.15 x 0.4, full rgl layout",
        "",
        f"{aniso['seconds']} s; Mitsuba's sphere against roughconductor (alpha_u 0.15, alpha_v 0.4) at 0/50/75 deg: "
        + " / ".join(f"{e:.2%}" for e in aniso["render"])
        + "; eval at 0/30/45/60 deg: "
        + " / ".join(f"{e:.2%}" for e in aniso["eval"]),
        "",
        "![anisotropic spheres](render_accuracy_anisotropic.png)",
        "",
        "## Brushed grooves (brushed_aluminium), full rgl layout",
        "",
        f"{grooves['seconds']} s. No model describes them: the render, and Mitsuba's albedo by its own importance "
        "sampling (40,000 samples) against the table's:",
        "",
        markdown_table(
            grooves["albedo"],
            {
                "theta_i": lambda r: r["theta_i"],
                "Mitsuba": lambda r: f"{r['mitsuba']} +- {r['mitsuba_stderr']}",
                "table": lambda r: r["table"],
            },
        ),
        "",
        "![brushed grooves](render_accuracy_brushed.png)",
        "",
        "## The default scene at equal cost",
        "",
        "The worst surface error among each cell's lobe bins (those holding 90% of its energy), largest over the",
        "incident cells and their median, with the same total rays on the default cells and on the rgl layout, and",
        "Mitsuba's sphere of each against roughconductor (the largest of the three lights). At equal rays the rgl",
        "layout's bins hold fewer rays each where it has more of them (the full layout: 385 incident nodes for 64",
        "cells), but none of its lobe's bins is starved, and what a renderer draws is another matter:",
        "",
        markdown_table(
            default,
            {
                "layout": lambda r: r["layout"],
                "rays": lambda r: f"{r['rays']:,}",
                "s": lambda r: r["seconds"],
                "worst (largest)": lambda r: f"{r['worst_lobe_bin_surface_error']:.1%}",
                "worst (median)": lambda r: f"{r['median_over_cells']:.1%}",
                "bins": lambda r: f"{r['bins']:,}",
                "render": lambda r: f"{r['render']:.1%}",
            },
        ),
    ]
    publish("render_accuracy", rows, summary)


if __name__ == "__main__":
    main()
