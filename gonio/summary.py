"""What the commands print: a run's summary, a table's contents, a surface's statistics, a comparison.

Text for people and JSON for programs come from the same numbers. Every
error printed says what it is an error of: Monte Carlo (this surface, these
rays) or surface (the material the surface is a sample of).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from . import fitting
from .estimate import relative_error
from .heightfield import SEAM_LIMIT
from .scene import Scene
from .schema import ray_cap
from .table import BRDFTable


def json_text(value, indent=None) -> str:
    """Strict JSON: nan and infinities (undefined metrics) become null."""

    def finite(v):
        if isinstance(v, dict):
            return {k: finite(x) for k, x in v.items()}
        if isinstance(v, (list, tuple, np.ndarray)):
            return [finite(x) for x in v]
        if isinstance(v, (float, np.floating)):
            return float(v) if np.isfinite(v) else None
        if isinstance(v, np.generic):
            return v.item()
        return v

    return json.dumps(finite(value), indent=indent, allow_nan=False)


def print_surface(report, what: str) -> None:
    st = report.stats
    (ny, nx), (Lx, Ly) = st.shape, st.size
    dx, dy = Lx / nx, Ly / ny
    print(f"surface: {what}")
    print(f"  samples {nx} x {ny}, size {Lx:g} x {Ly:g}, {'periodic' if st.periodic else 'finite patch'}")
    print(f"  rms height          {st.rms_height:.4g}")
    cxy = st.slope_covariance[0][1]
    print(f"  rms slope           x {st.rms_slope[0]:.4f}  y {st.rms_slope[1]:.4f}  (covariance xy {cxy:.3g})")
    print(f"  alpha (Beckmann)    x {st.alpha[0]:.4f}  y {st.alpha[1]:.4f}")
    print(
        f"  principal alphas    {st.alpha_principal[0]:.4f}, {st.alpha_principal[1]:.4f} "
        f"(first axis at {st.rotation_deg:.1f} deg from x); ratio x/y {_ratio(*st.alpha)}"
    )
    lx, ly = st.correlation_length
    print(f"  correlation length  x {lx:.4g} ({lx / dx:.1f} samples)  y {ly:.4g} ({ly / dy:.1f} samples)  (1/e)")
    if st.seam_jump is not None:
        flag = "  <- a cliff at the edges" if max(st.seam_jump) > SEAM_LIMIT else ""
        print(f"  seam jump           x {st.seam_jump[0]:.2f}  y {st.seam_jump[1]:.2f}  (x the RMS step inside){flag}")
    print(f"  facets              {st.facets:,}; area {st.facet_area / st.projected_area:.4f} x projected")
    ndf = report.ndf
    print(f"normal distribution D ({ndf.partition.scheme} {ndf.partition.resolution[0]}):")
    print(f"  int D cos dw        {ndf.normalisation():.9f}")
    for name, err in report.ndf_errors().items():
        dist = report.models[name]
        print(
            f"  vs {name:<8} alpha {dist.alpha_x:.4f} x {dist.alpha_y:.4f}: relative L2 {err['relative_l2']:.2%}, "
            f"misplaced projected area {err['total_variation']:.2%}"
        )
    if not report.models:
        print("  (no model comparison: the surface has no slope along one axis, D is a delta there)")
    m = report.masking
    if m is None:
        return
    closure = report.closure()
    print(f"masking G1 ({m.rays:,} rays per direction, {m.G1.size} directions, theta {_span(m.theta)} deg):")
    print(
        f"  traced vs area identity: max |difference| {closure['max_abs_difference']:.4f}, "
        f"{closure['max_abs_z']:.1f} standard errors; lost rays {m.unresolved.max():.2%}"
    )
    print(f"  {'theta_o (deg)':<15}" + " ".join(f"{np.degrees(t):7.0f}" for t in m.theta))
    print(f"  {'G1 traced':<15}" + " ".join(f"{g:7.4f}" for g in m.G1.mean(axis=1)))
    for name, err in report.masking_errors().items():
        print(f"  {'Smith-' + name:<15}" + " ".join(f"{e:+7.2%}" for e in err["by_theta"].values()))


def _ratio(a: float, b: float) -> str:
    return f"{a / b:.3f}" if b > 0 else "inf"


def _span(theta: np.ndarray) -> str:
    return f"{np.degrees(theta.min()):g}-{np.degrees(theta.max()):g}"


def print_run(
    table: BRDFTable, scene: Scene, output: Path, seconds: float, executor: str, kept: np.ndarray | None = None
) -> None:
    """What a run made and what it cost; rates count only the cells traced in it, not those ``kept`` from before."""
    albedo, absorbed = table.albedo(), table.energy["absorbed"]
    rel = table.relative_error()[:, 0]
    surface = table.has_surface_error
    rel_s = table.relative_error(error="surface")[:, 0] if surface else np.full(table.incident.n, np.nan)
    inc, names = table.incident, [str(c) for c in table.channels]
    print(f"scene: {scene.source}")
    print(
        f"incident: {inc.scheme} {inc.resolution} ({inc.n} cells), "
        f"receiver: {table.outgoing.scheme} {table.outgoing.resolution} ({table.outgoing.n} cells)"
    )
    if len(names) > 1:
        print(f"channels: {', '.join(names)} (albedo and absorbed per channel; rel.err of the first)")
    many = len(names) > 4  # then the range over channels

    def per_channel(row: np.ndarray) -> str:
        return f"{row.min():.4f}-{row.max():.4f}" if many else " ".join(f"{v:.4f}" for v in row)

    width = max(8, len(per_channel(albedo[0])))
    fresnel = scene.effects["fresnel"] != "none"
    extra = f"  {'absorbed':>{width}}" if fresnel else ""
    print(f" cell  theta_i  phi_i  {'albedo':>{width}}{extra}  trapped  unresolved   rel.mc  rel.surf")
    for i in np.flatnonzero(table.stats["done"]):
        extra = f"  {per_channel(absorbed[i]):>{width}}" if fresnel else ""
        print(
            f"{i:5d} {np.degrees(inc.theta_center[i]):7.1f} {np.degrees(inc.phi_center[i]):6.1f}  "
            f"{per_channel(albedo[i]):>{width}}{extra} {table.energy['trapped'][i, 0]:8.4f} "
            f"{table.energy['unresolved'][i, 0]:10.2e} {rel[i]:8.2%} {_percent(rel_s[i]):>9}"
        )
    if table.target_split:
        print(split_line(table.target_split))
    target = scene.simulation.get("target_error")
    if target is not None:
        print(target_line(table, scene))
    traced = np.ones(inc.n, bool) if kept is None else ~kept  # (simulate refused a partial of another scene)
    rays, segments = int(table.stats["rays"][traced].sum()), int(table.stats["segments"][traced].sum())
    resumed = "" if traced.all() else f" in {traced.sum()} cells traced now ({inc.n - traced.sum()} kept from before)"
    print(
        f"rays: {rays:,} primary, {segments:,} segments{resumed}; {rays / seconds / 1e6:.3f} M rays/s, "
        f"{segments / seconds / 1e6:.3f} M segments/s; {seconds:.2f} s on {executor}"
    )
    of_surface = _percent(np.nanmax(rel_s)) if surface else "unknown"
    print(
        f"accuracy: largest relative standard error over the bins holding 90% of each cell's reflected energy: "
        f"Monte Carlo {np.nanmax(rel):.2%} (this surface), surface {of_surface} "
        f"(the material: {table.surface_error.get('note', 'a table without one')})"
    )
    print(pooling_line(table))
    print(
        f"energy: max |closure - 1| = {np.abs(table.energy_closure()).max():.1e}, "
        f"largest unresolved fraction {table.energy['unresolved'].max():.1e}"
    )
    print(f"wrote {output}")


def split_line(split: dict) -> str:
    """One line: what ``surface.realisations = "auto"`` worked out (:func:`gonio.run.resolved`), and expected."""
    N, R = split["realisations"], split["rays_per_realisation"]
    out = "" if split["reached"] else "; max_rays_per_cell allows no more, so the target is out of reach"
    return (
        f"realisations 'auto': {N} surfaces x {R:,} rays per cell ({N * R:,} in all), the cheapest split to a "
        f"{split['target']:.2%} surface error by a calibration: worst lobe bin about {split['expected_error']:.2%}, "
        f"about {split['seconds']:,.0f} s{out}"
    )


def pooling_line(table) -> str:
    """One line: which symmetries of the material the table's bins were pooled over, and how many images."""
    if not table.pooling:
        return "pooled: no, each bin from its own cell pair"
    images = table.images
    spread = f", {int(images.min())}-{int(images.max())} images per bin" if images is not None else ""
    return f"pooled over {', '.join(table.pooling['symmetries'])} ({table.pooling['elements']} maps{spread})"


def _percent(value: float) -> str:
    return f"{value:.2%}" if np.isfinite(value) else "n/a"


def target_line(table: BRDFTable, scene: Scene) -> str:
    """Whether a run with ``target_error`` met it, per cell; with a surface target, where rays could not."""
    sim = scene.simulation
    target, kind = sim["target_error"], sim.get("target_error_kind", "mc")
    done = table.stats["done"].astype(bool)
    worst = table.relative_error(error=kind)[done].max(axis=1)
    r = table.stats["rays"][done]
    of = "surface error" if kind == "surface" else "Monte Carlo error"
    line = (
        f"target {of} {target:.2%}: met in {int(np.sum(worst <= target))} of {done.sum()} cells with "
        f"{r.min():,} to {r.max():,} rays per cell (cap {ray_cap(sim):,})"
    )
    if kind != "surface":
        return line
    floor = relative_error(table.brdf, table.surface_part(), table.P_out)[done].max(axis=1)
    short = (worst > target) & (floor > target)
    if short.any():
        line += (
            f"; in {int(short.sum())} cells more rays cannot reach it: the surface part alone is "
            f"{floor[short].min():.2%} to {floor[short].max():.2%} (gonio plan tells what would)"
        )
    return line


def table_info(table: BRDFTable) -> dict:
    """What ``gonio info`` reports, as plain data."""
    done = table.stats["done"]
    albedo = table.albedo()[done]
    rel = table.relative_error()[done]
    rel_s = table.relative_error(error="surface")[done] if table.has_surface_error else np.full(1, np.nan)
    return {
        "format_version": 1,
        "gonio_version": table.version,
        "created": table.created,
        "complete": table.complete,
        "cells_done": int(done.sum()),
        "incident": {
            "scheme": table.incident.scheme,
            "resolution": table.incident.resolution,
            "cells": table.incident.n,
        },
        "outgoing": {
            "scheme": table.outgoing.scheme,
            "resolution": table.outgoing.resolution,
            "cells": table.outgoing.n,
        },
        "channels": [str(c) for c in table.channels],
        "rays": int(table.stats["rays"].sum()),
        "segments": int(table.stats["segments"].sum()),
        "cell_seconds": float(table.stats["seconds"].sum()),  # summed over cells, not wall time
        "albedo_min": float(albedo.min()) if albedo.size else None,
        "albedo_max": float(albedo.max()) if albedo.size else None,
        "max_relative_stderr": float(np.nanmax(rel)) if np.isfinite(rel).any() else None,
        "max_relative_stderr_surface": float(np.nanmax(rel_s)) if np.isfinite(rel_s).any() else None,
        "surface_error": table.surface_error.get("note", "none (a table older than /stderr_surface)"),
        "pooling": pooling_line(table),
        "target_split": split_line(table.target_split) if table.target_split else None,
        "by_order": _by_order_line(table),
        "warnings": table.warnings,
        "max_energy_closure_error": float(np.abs(table.energy_closure()[done]).max(initial=0.0)),
        "max_unresolved": float(table.energy["unresolved"][done].max(initial=0.0)),
        "scene": table.scene,
    }


def show_params(params: dict, errors: dict | None = None) -> str:
    def one(k, v):
        scale = np.degrees(1) if k in fitting.ANGLES else 1
        err = f" +- {errors[k] * scale:.2g}" if errors and k in errors else ""
        return f"{k} = {v * scale:.5g}{err}{' deg' if k in fitting.ANGLES else ''}"

    return ", ".join(one(k, v) for k, v in params.items())


ERROR_NAMES = {"mc": "Monte Carlo error (this surface)", "surface": "surface error (the material)"}


def print_comparison(c, table: BRDFTable, seconds: float) -> None:
    o = c.overall
    mc, surface = o["noise_l2"], o["surface_l2"]
    if surface is None:
        alone = f"Monte Carlo noise alone {mc:.3g}; the table has no surface error"
    else:
        alone = f"the table's errors alone {np.hypot(mc, surface):.3g}: Monte Carlo {mc:.3g}, surface {surface:.3g}"
    print(f"relative L2 error {o['relative_l2']:.4g} over {o['bins']:,} bins ({alone})")
    p = "" if np.isfinite(o["p_value"]) else "; no p-value: the bins share the surface"
    print(
        f"chi2/dof {o['chi2_per_dof']:.4g} in units of the {ERROR_NAMES[c.error]} "
        f"({o['dof']:,} bins with enough rays{p}), max |z| {o['max_abs_z']:.3g}"
    )
    if "quadrature_error" in o:
        state = (
            "every cell average within 1e-3 of itself or a tenth of the table's error"
            if o.get("quadrature_converged", True)
            else "not converged within the refinement's budget: the error stated is its estimate, beyond tolerance"
        )
        error = o["quadrature_error"]
        print(f"projection: estimated quadrature error {error:.1e} of each cell's albedo at most ({state})")
    print(f"max |model - table| {o['max_abs']:.4g} 1/sr, max |albedo difference| {o['max_albedo_difference']:.4g}")
    print(f"cell  theta_i  phi_i   rel.L2   albedo table +- stderr ({c.error})   model")
    for i in np.flatnonzero(c.mask.any(axis=1)):
        print(
            f"{i:4d}  {np.degrees(table.incident.theta_center[i]):7.1f}"
            f"  {np.degrees(table.incident.phi_center[i]):5.1f}  {c.relative_l2[i]:7.4f}"
            f"   {c.albedo_table[i]:.4f} +- {c.albedo_stderr[i]:.1e}   {c.albedo_model[i]:.4f}"
        )
    print(f"{seconds:.2f} s")


def _by_order_line(table) -> str | None:
    """What a table keeps by scattering order, in words (None if nothing)."""
    if not table.by_order:
        return None
    sides = "f_ij and the BTDF" if "btdf" in table.by_order else "f_ij"
    return f"{sides} of orders 1, 2 and >= 3 with both errors (/by_order)"
