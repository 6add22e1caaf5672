"""Figures (matplotlib, no display needed: figures are drawn off screen and saved)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from .heightfield import Heightfield
from .mesh import Tile
from .surface import SurfaceReport, project
from .vec import spherical


def surface_figure(hf: Heightfield, tile: Tile, report: SurfaceReport, title: str = "") -> Figure:
    """Height map, slope histograms, measured D and G1 next to the report's models.

    Analytic D is shown projected on the same cells as the measurement, so
    the two are the same quantity (the projected-solid-angle cell average).
    Without a masking measurement the G1 panel shows the models alone.
    """
    stats, ndf, masking, models = report.stats, report.ndf, report.masking, report.models
    fig = Figure(figsize=(11, 8.5), layout="constrained")
    (ax_h, ax_s), (ax_d, ax_g) = fig.subplots(2, 2)
    if title:
        fig.suptitle(title)

    Lx, Ly = hf.size
    image = ax_h.imshow(hf.height, origin="lower", extent=(0, Lx, 0, Ly), cmap="gray", interpolation="nearest")
    fig.colorbar(image, ax=ax_h, label="height")
    ax_h.set(xlabel="x", ylabel="y", title=f"height map ({hf.shape[1]} x {hf.shape[0]}, rms {stats.rms_height:.3g})")

    n = tile.planes[:, :3]
    for k, (axis, color) in enumerate((("x", "C0"), ("y", "C1"))):
        slope = -n[:, k] / n[:, 2]
        ax_s.hist(slope, bins=120, density=True, histtype="step", color=color, label=f"dz/d{axis}")
        sigma = stats.rms_slope[k]
        if sigma > 0:
            s = np.linspace(slope.min(), slope.max(), 400)
            gauss = np.exp(-0.5 * ((s - stats.mean_slope[k]) / sigma) ** 2) / (sigma * np.sqrt(2 * np.pi))
            ax_s.plot(s, gauss, color=color, ls=":", label=f"Gaussian, alpha_{axis} = {stats.alpha[k]:.3f}")
    ax_s.set(xlabel="facet slope", ylabel="density", title="slope histogram (facets, by projected area)")
    ax_s.legend(fontsize=8)

    part = ndf.partition
    theta_m = np.degrees(part.theta_center)
    shown = ndf.D > 0
    ax_d.semilogy(theta_m[shown], ndf.D[shown], "k.", ms=4, label="measured (mesh facets)")
    for (name, dist), marker in zip(models.items(), ("o", "s", "^"), strict=False):
        model = project(dist.D, part)
        keep = model > 1e-6 * ndf.D.max()
        ax_d.semilogy(theta_m[keep], model[keep], marker, mfc="none", ms=5, alpha=0.6, label=f"{name} {_alphas(dist)}")
    ax_d.set(xlabel="theta_m of cell (deg)", ylabel="D, cell average (1/sr)")
    ax_d.set_title(f"normal distribution, {part.scheme} {part.resolution[0]}: int D cos = {ndf.normalisation():.6f}")
    ax_d.legend(fontsize=8)

    theta_o = np.degrees(masking.theta) if masking is not None else np.arange(0, 90, 5.0)
    phi = masking.phi if masking is not None else np.radians(np.arange(0, 360, 45.0))
    for j in range(0 if masking is None else len(masking.phi)):
        ax_g.errorbar(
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
        ax_g.plot(t, dist.G1(w).mean(axis=1), ls=ls, label=f"Smith-{name}, mean over phi")
    traced = "not traced" if masking is None else f"{masking.rays:,} rays per direction x {masking.G1.size} directions"
    ax_g.set(xlabel="theta_o (deg)", ylabel="G1(wo)", ylim=(0, 1.05), title=f"masking, {traced}")
    if models or masking is not None:
        ax_g.legend(fontsize=8)
    return fig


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
