"""Which Smith do the traced surfaces follow? Gaussian surfaces against uncorrelated and height-correlated Smith.

Gaussian surfaces of Beckmann roughness alpha 0.05 to 1, collimated
incidence at theta_i 0 to 85 deg, single scattering, F = 1, traced on enough
realisations that the table's own error (Monte Carlo and surface, as a
relative L2 over the receiver) is about 1% or less, against the two
Beckmann-Smith forms of :mod:`gonio.models`:

- uncorrelated: ``G = G1(wi) G1(wo)``;
- height-correlated: ``G = 1 / (1 + Lambda(wi) + Lambda(wo))`` (Heitz 2014, eq. 99).

For each direction: the relative L2 error against each form, chi2/dof in
units of the table's surface error, and the albedo difference in units of
the albedo's surface error (z). The mesh is refined from 8 to 16 samples per
correlation length (the same number of correlation lengths per period) to
tell the mesh's own error (discretisation) from the physics.

    python scripts/smith_validation.py [--quick]

Writes outputs/studies/smith_validation.{csv,md,png}.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _study import OUT, markdown_table, publish, table_for
from matplotlib.figure import Figure

import gonio
from gonio import models
from gonio.plot import save

ALPHAS = (0.05, 0.2, 0.5, 1.0)
THETAS = (0.0, 30.0, 50.0, 65.0, 75.0, 85.0)
FORMS = {"uncorrelated": "smith", "height-correlated": "height-correlated"}
PERIOD_LENGTHS = 32  # correlation lengths per period, at either sampling
ALBEDO_FLOOR = 1e-4  # the albedo's error is at least the projection's (1e-3 per cell, far less on the albedo)


def scene(alpha: float, samples: int, realisations: int, rays: int) -> dict:
    resolution = PERIOD_LENGTHS * samples
    return {
        "surface": {
            "generator": "gaussian",
            "resolution": resolution,
            "correlation_length": samples / resolution,
            "alpha": alpha,
            "realisations": realisations,
        },
        "incident": {"scheme": "directions", "directions": [[t, 0.0] for t in THETAS]},
        "receiver": {"resolution": 16},
        "simulation": {"rays_per_cell": rays, "seed": 1},
    }


def floor(table: gonio.BRDFTable) -> np.ndarray:
    """The relative L2 error the table's own errors (surface, Monte Carlo included) give, per direction."""
    P = table.outgoing.projected_solid_angle
    return np.sqrt((table.stderr_surface[..., 0] ** 2 @ P) / (table.brdf[..., 0] ** 2 @ P))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a quarter of the realisations and rays (about 2% error)")
    args = ap.parse_args()
    realisations, rays = (32, 500_000) if args.quick else (128, 8_000_000)
    rows = []
    for samples in (8, 16):
        for alpha in ALPHAS:
            raw = scene(alpha, samples, realisations, rays)
            table, seconds = table_for(f"smith_a{alpha}_l{samples}{'_quick' if args.quick else ''}", raw)
            P = table.outgoing.projected_solid_angle
            own = floor(table)
            albedo, albedo_sd = table.albedo()[:, 0], table.albedo_stderr("surface")[:, 0]
            comparisons = {
                name: gonio.compare.compare(table, models.MicrofacetBRDF(models.Beckmann(alpha), masking=masking))
                for name, masking in FORMS.items()
            }
            for i, theta in enumerate(THETAS):
                row = {
                    "samples_per_l": samples,
                    "alpha": alpha,
                    "theta_i": theta,
                    "realisations": realisations,
                    "rays": int(table.stats["rays"][i]),
                    "table_error_l2": round(float(own[i]), 4),
                    "albedo": round(float(albedo[i]), 5),
                    "albedo_stderr": round(float(albedo_sd[i]), 5),
                    "seconds": round(seconds, 1),
                }
                for name, c in comparisons.items():
                    model_albedo = float(c.model_values[i] @ P)
                    row[f"l2_{name}"] = round(float(c.relative_l2[i]), 4)
                    row[f"chi2_{name}"] = round(float(c.chi2[i] / c.dof[i]), 2)
                    row[f"albedo_{name}"] = round(model_albedo, 5)
                    sd = max(float(albedo_sd[i]), ALBEDO_FLOOR)  # 0 where every ray escapes on every piece
                    row[f"z_{name}"] = round((float(albedo[i]) - model_albedo) / sd, 1)
                rows.append(row)
                print(
                    f"l = {samples:2d} samples, alpha {alpha:4}, theta_i {theta:4.0f}: table error {own[i]:.2%}; "
                    + "; ".join(
                        f"{n} L2 {row[f'l2_{n}']:.2%} chi2/dof {row[f'chi2_{n}']:.2f} albedo z {row[f'z_{n}']:+.1f}"
                        for n in FORMS
                    ),
                    flush=True,
                )
    _figure(rows)
    publish("smith_validation", rows, _summary(rows, realisations, rays))


def _verdict(rows: list[dict]) -> list[str]:
    """Per alpha, at the finer mesh: which form is within the errors where, and where each fails."""
    out = []
    for alpha in ALPHAS:
        fine = [r for r in rows if r["alpha"] == alpha and r["samples_per_l"] == 16]
        parts = []
        for name in FORMS:
            bad = [r for r in fine if abs(r[f"z_{name}"]) > 3 or r[f"chi2_{name}"] > 2]
            if not bad:
                parts.append(f"{name} holds at every theta_i (|z| <= 3, chi2/dof <= 2)")
            else:
                worst = max(bad, key=lambda r: abs(r[f"z_{name}"]))
                where = ", ".join(f"{r['theta_i']:g}" for r in bad)
                parts.append(
                    f"{name} fails at theta_i {where} deg (worst {worst['theta_i']:g} deg: its albedo "
                    f"{worst[f'albedo_{name}']:.4f} where the surfaces give {worst['albedo']:.4f} +- "
                    f"{worst['albedo_stderr']:.4f}, z = {worst[f'z_{name}']:+.1f}; L2 {worst[f'l2_{name}']:.1%})"
                )
        out.append(f"- alpha {alpha}: " + "; ".join(parts) + ".")
        closer = sum(abs(r["z_height-correlated"]) < abs(r["z_uncorrelated"]) for r in fine if r["theta_i"] > 0)
        out.append(f"  Height-correlated is the closer in albedo at {closer} of {len(fine) - 1} oblique angles.")
    return out


def _summary(rows: list[dict], realisations: int, rays: int) -> list[str]:
    columns = {
        "l (samples)": lambda r: r["samples_per_l"],
        "alpha": lambda r: r["alpha"],
        "theta_i": lambda r: f"{r['theta_i']:g}",
        "table error": lambda r: f"{r['table_error_l2']:.2%}",
        "albedo": lambda r: f"{r['albedo']:.4f} +- {r['albedo_stderr']:.4f}",
    }
    for name in FORMS:
        columns[f"{name}: L2"] = lambda r, n=name: f"{r[f'l2_{n}']:.2%}"
        columns[f"{name}: chi2/dof"] = lambda r, n=name: f"{r[f'chi2_{n}']:.2f}"
        columns[f"{name}: albedo z"] = lambda r, n=name: f"{r[f'z_{n}']:+.1f}"
    drift = []
    for alpha in ALPHAS:
        for theta in THETAS:
            a8, a16 = (
                next(r for r in rows if r["alpha"] == alpha and r["theta_i"] == theta and r["samples_per_l"] == s)
                for s in (8, 16)
            )
            sd = max(np.hypot(a8["albedo_stderr"], a16["albedo_stderr"]), ALBEDO_FLOOR)
            drift.append(abs(a16["albedo"] - a8["albedo"]) / sd)
    return [
        "# Which Smith do the traced surfaces follow?",
        "",
        f"Gaussian surfaces ({PERIOD_LENGTHS} correlation lengths per period), {realisations} realisations, "
        f"{rays:,} rays per direction, single scattering, F = 1, Shirley-Chiu 16 x 16 receiver; collimated "
        "incidence. 'table error' is the relative L2 error the table's own surface error (Monte Carlo included) "
        "gives; 'L2' the relative L2 error of each Smith form (converged projection); chi2/dof in units of the "
        "surface error; 'albedo z' the albedo difference (table - model) in units of the albedo's surface error.",
        "",
        "## Verdict (l = 16 samples)",
        "",
        *_verdict(rows),
        "",
        f"Mesh refinement from 8 to 16 samples per correlation length moves the albedo by at most "
        f"{max(drift):.1f} of its standard errors (median {np.median(drift):.1f}): "
        + (
            "the differences from Smith are physics, not discretisation."
            if max(drift) < 3
            else "part of the differences is the mesh's own."
        ),
        "",
        markdown_table(rows, columns),
        "",
        "The figure `smith_validation.png` shows the albedo against theta_i with both forms.",
    ]


def _figure(rows: list[dict]) -> None:
    fig = Figure(figsize=(4 * len(ALPHAS), 3.6), layout="constrained")
    for ax, alpha in zip(fig.subplots(1, len(ALPHAS)), ALPHAS, strict=True):
        for samples, marker in ((8, "o"), (16, "s")):
            pts = [r for r in rows if r["alpha"] == alpha and r["samples_per_l"] == samples]
            ax.errorbar(
                [r["theta_i"] for r in pts],
                [r["albedo"] for r in pts],
                yerr=[r["albedo_stderr"] for r in pts],
                fmt=marker,
                mfc="none",
                label=f"traced, l = {samples} samples",
            )
        fine = [r for r in rows if r["alpha"] == alpha and r["samples_per_l"] == 16]
        for name, style in zip(FORMS, ("-", "--"), strict=True):
            ax.plot([r["theta_i"] for r in fine], [r[f"albedo_{name}"] for r in fine], style, label=f"Smith, {name}")
        ax.set(title=f"Beckmann alpha {alpha}", xlabel="theta_i (deg)", ylabel="single-scattering albedo")
    fig.axes[0].legend(fontsize=7)
    save(fig, OUT / "smith_validation.png")


if __name__ == "__main__":
    began = time.perf_counter()
    main()
    print(f"{time.perf_counter() - began:.0f} s")
