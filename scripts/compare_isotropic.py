"""Simulated Gaussian surfaces against the isotropic analytic models, fitted.

For Gaussian surfaces of Beckmann roughness 0.1, 0.2, 0.4 and 0.6 (512 x 512,
correlation length 8 samples, single scattering, F = 1), fit Beckmann, GGX,
Cook-Torrance, Phong and Blinn-Phong, and report each fit's parameters, its
residual (projected-weighted relative L2 error) overall, away from grazing
(theta_i < 60 deg) and at grazing incidence, its chi-square per degree of
freedom and its worst albedo error. The fitted Beckmann alpha is set
against the surface's own slope statistics.

    python scripts/compare_isotropic.py [--rays N] [--fresh]

Writes outputs/studies/compare_isotropic.{csv,md} and figures next to them.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from _study import OUT, fitted_text, markdown_table, plus_minus, publish, table_for

import gonio
from gonio import fitting
from gonio.plot import brdf_figure, fit_figure, save

ALPHAS = (0.1, 0.2, 0.4, 0.6)
FAMILIES = ("beckmann", "ggx", "cook-torrance", "phong", "blinn-phong")
GRAZING = np.radians(60.0)


def scene(alpha: float, rays: int) -> dict:
    return {
        "surface": {"generator": "gaussian", "resolution": 512, "correlation_length": 1 / 64, "alpha": alpha},
        "incident": {"scheme": "shirley-chiu", "resolution": 8},
        "receiver": {"scheme": "shirley-chiu", "resolution": 32},
        "simulation": {"rays_per_cell": rays, "max_bounces": 1, "seed": 0},
    }


def split_residual(c, table, grazing: bool) -> float:
    """Relative L2 error over the incident cells on one side of 60 deg."""
    keep = (table.incident.theta_center > GRAZING) == grazing
    P = table.incident.projected_solid_angle[keep, None] * table.outgoing.projected_solid_angle[None, :]
    d, t = (c.model_values - c.table_values)[keep], c.table_values[keep]
    return float(np.sqrt(np.sum(P * d**2) / np.sum(P * t**2)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rays", type=int, default=200_000, help="rays per incident cell")
    parser.add_argument("--fresh", action="store_true", help="simulate again even if a table exists")
    args = parser.parse_args()
    rows, notes, findings = [], [], []
    for alpha in ALPHAS:
        raw = scene(alpha, args.rays)
        table, sim_seconds = table_for(f"isotropic_a{alpha:g}", raw, args.fresh)
        stats = gonio.surface_stats(gonio.Scene.from_dict(raw).heightfield())
        slope_alpha = float(np.sqrt((stats.alpha[0] ** 2 + stats.alpha[1] ** 2) / 2))
        fits = []
        for name in FAMILIES:
            f = fitting.fit(table, name)
            fits.append(f)
            o = f.comparison.overall
            rows.append(
                {
                    "alpha_target": alpha,
                    "alpha_surface": round(slope_alpha, 5),
                    "model": name,
                    "params": json.dumps({k: round(v, 5) for k, v in f.params.items()}),
                    "fitted": fitted_text(f),
                    "error_kind": f.comparison.error,
                    "stderr": json.dumps({k: float(f"{v:.2g}") for k, v in f.stderr.items()}),
                    "residual": round(f.residual, 5),
                    "residual_below_60": round(split_residual(f.comparison, table, False), 5),
                    "residual_above_60": round(split_residual(f.comparison, table, True), 5),
                    "noise_l2": round(o["noise_l2"], 5),
                    "chi2_per_dof": round(o["chi2_per_dof"], 3),
                    "max_albedo_error": round(o["max_albedo_difference"], 5),
                    "fit_seconds": round(f.seconds, 2),
                    "simulation_seconds": round(sim_seconds, 1),
                }
            )
            print(f"alpha {alpha}: {name:14s} residual {f.residual:.4f}  {rows[-1]['params']}", flush=True)
        beck, ggx, ct = fits[0].params["alpha"], fits[1].params["alpha"], fits[2].params
        beck_err, ct_err = fits[0].stderr["alpha"], fits[2].stderr
        findings.append(
            f"- alpha {alpha}: GGX fits alpha {plus_minus(ggx, fits[1].stderr['alpha'])} = {ggx / beck:.3f} x "
            f"Beckmann's and leaves {fits[1].residual / fits[0].residual:.1f} x its residual; Cook-Torrance "
            f"s = {plus_minus(ct['s'], ct_err['s'])} (pi/4 = {np.pi / 4:.3f}: "
            f"{(ct['s'] - np.pi / 4) / ct_err['s']:+.1f} sigma), m = {plus_minus(ct['m'], ct_err['m'])}, "
            f"rho_d = {plus_minus(ct['rho_d'], ct_err['rho_d'])}; Phong n = "
            f"{plus_minus(fits[3].params['n'], fits[3].stderr['n'])} with ks = "
            f"{plus_minus(fits[3].params['ks'], fits[3].stderr['ks'])}, residual {fits[3].residual:.3f}"
        )
        notes.append(
            f"- alpha {alpha}: surface slope alpha {slope_alpha:.4f}, fitted Beckmann alpha "
            f"{plus_minus(beck, beck_err)} ({100 * (beck / slope_alpha - 1):+.2f}%, "
            f"{(beck - slope_alpha) / beck_err:+.1f} sigma), residual {fits[0].residual:.4f} "
            f"(noise floor {fits[0].comparison.overall['noise_l2']:.4f})"
        )
        save(
            fit_figure(fits, table, f"Gaussian surface, alpha {alpha}: fitted isotropic models"),
            OUT / f"isotropic_a{alpha:g}_fits.png",
        )
        cell = int(np.argmin(np.abs(table.incident.theta_center - np.radians(61)) + table.incident.phi_center / 100))
        for f in (fits[0], fits[3]):
            title = f"Gaussian alpha {alpha} vs fitted {f.family}"
            save(brdf_figure(table, cell, f.comparison, title), OUT / f"isotropic_a{alpha:g}_{f.family}.png")
    columns = {
        "alpha": lambda r: r["alpha_target"],
        "model": lambda r: r["model"],
        "fitted parameters (+- standard error)": lambda r: r["fitted"],
        "residual": lambda r: r["residual"],
        "theta_i < 60 deg": lambda r: r["residual_below_60"],
        "theta_i > 60 deg": lambda r: r["residual_above_60"],
        "noise": lambda r: r["noise_l2"],
        "chi2/dof": lambda r: r["chi2_per_dof"],
        "max albedo error": lambda r: r["max_albedo_error"],
        "fit s": lambda r: r["fit_seconds"],
    }
    text = [
        "# Simulated Gaussian surfaces against isotropic analytic models",
        "",
        f"Gaussian surfaces 512 x 512, correlation length 8 samples, single scattering, F = 1; "
        f"Shirley-Chiu 8 x 8 incident, 32 x 32 outgoing cells, {args.rays:,} rays per incident cell. "
        "Residual: projected-weighted relative L2 error of the fitted model (DESIGN §3 cell averages); "
        f"noise: the residual the table's own noise gives. Fitted parameters carry their standard error of the "
        f"{rows[0]['error_kind']} kind (the material: the spread of the table's groups of surface pieces); a "
        "difference is also given in those errors (sigma). Against independent surfaces the fitted "
        "roughness's surface error has been found about 1.6 times smaller than the spread "
        "(tests/test_surface_error.py), so a sigma may overstate a difference's significance by that much.",
        "",
        markdown_table(rows, columns),
        "",
        "## Beckmann alpha against the surface's slope statistics",
        "",
        *notes,
        "",
        "## Where each model fails",
        "",
        *findings,
        "",
        "GGX's power-law tails do not belong to a Gaussian surface: to fit the lobe's energy it narrows the core. "
        "Cook-Torrance as written carries 4/pi too much specular energy (see gonio.models.CookTorrance), "
        "which its s absorbs, and its V-groove masking leaves it behind Smith at large roughness. "
        "Phong and Blinn-Phong have no masking, no Fresnel and no foreshortening of the lobe: "
        "their fixed-shape lobes give the plastic look.",
    ]
    publish("compare_isotropic", rows, text)


if __name__ == "__main__":
    main()
