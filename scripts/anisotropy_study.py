"""Anisotropy on brushed grooves: fitted alpha_x / alpha_y against the surface's slope statistics.

Brushed surfaces (grooves of roughness 0.3 across, 16:1 correlation
lengths, plus isotropic noise) at several noise levels set the anisotropy
ratio alpha_x / alpha_y from about 0.3 to 0.7; two more turn the brushing
direction by 30 and 60 degrees. For each simulated table (single
scattering, F = 1) fit anisotropic Beckmann, GGX and Ward and set the fitted
ratio and axis against the slope statistics of the mesh (moment-matched
Beckmann roughness along the principal axes).

    python scripts/anisotropy_study.py [--rays N] [--fresh]

Writes outputs/studies/anisotropy_study.{csv,md} and elongation figures.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from _study import OUT, markdown_table, plus_minus, publish, table_for

import gonio
from gonio import fitting
from gonio.plot import brdf_figure, save

CASES = [  # (noise_alpha, brushing direction in degrees)
    (0.1, 0.0),
    (0.15, 0.0),
    (0.2, 0.0),
    (0.3, 0.0),
    (0.1, 30.0),
    (0.1, 60.0),
]
FAMILIES = ("beckmann-aniso", "ggx-aniso", "ward-aniso")


def scene(noise: float, rotation: float, rays: int) -> dict:
    surface = {
        "generator": "brushed",
        "resolution": 512,
        "correlation_length": 1 / 64,
        "along_length": 1 / 4,
        "alpha": 0.3,
        "noise_alpha": noise,
        "noise_correlation_length": 1 / 64,
        "rotation": rotation,
    }
    return {
        "surface": surface,
        "incident": {"scheme": "shirley-chiu", "resolution": 8},
        "receiver": {"scheme": "shirley-chiu", "resolution": 32},
        "simulation": {"rays_per_cell": rays, "max_bounces": 1, "seed": 0},
    }


def axis_text(row: dict) -> str:
    """The fitted axis with its error and its difference from the surface's, or x by the material's symmetry."""
    if row["axis_z"] is None:
        return "0 deg (mirror symmetry)"
    return f"{plus_minus(row['axis_deg'], row['axis_stderr_deg'])} deg ({row['axis_z']:+.1f} sigma)"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rays", type=int, default=200_000, help="rays per incident cell")
    parser.add_argument("--fresh", action="store_true", help="simulate again even if a table exists")
    args = parser.parse_args()
    rows = []
    for noise, rotation in CASES:
        raw = scene(noise, rotation, args.rays)
        name = f"brushed_n{noise:g}_r{rotation:g}"
        table, sim_seconds = table_for(name, raw, args.fresh)
        stats = gonio.surface_stats(gonio.Scene.from_dict(raw).heightfield())
        ax, ay = stats.alpha_principal
        for family in FAMILIES:
            f = fitting.fit(table, family)  # starts from the table's own lobe, not from the surface
            p, e = f.params, f.stderr  # errors of the table's default kind: the surface error (the material)
            ratio, (fitted, fitted_err) = ax / ay, f.ratio("alpha_x", "alpha_y")
            axis_err = float(np.degrees(e["rotation"]))
            # Pooled over the mirrors of its axes, the table is the material's and its axis is x by symmetry.
            mirrored = bool({"mirror_x", "mirror_y"} & set(table.pooling.get("symmetries", [])))
            axis_z = None if mirrored else round((np.degrees(p["rotation"]) - stats.rotation_deg) / axis_err, 2)
            rows.append(
                {
                    "noise_alpha": noise,
                    "brushing_deg": rotation,
                    "surface_alpha_x": round(ax, 5),
                    "surface_alpha_y": round(ay, 5),
                    "surface_axis_deg": round(stats.rotation_deg, 2),
                    "surface_ratio": round(ratio, 4),
                    "model": family,
                    "alpha_x": round(p["alpha_x"], 5),
                    "alpha_x_stderr": float(f"{e['alpha_x']:.2g}"),
                    "alpha_y": round(p["alpha_y"], 5),
                    "alpha_y_stderr": float(f"{e['alpha_y']:.2g}"),
                    "axis_deg": round(float(np.degrees(p["rotation"])), 2),
                    "axis_stderr_deg": float(f"{axis_err:.2g}"),
                    "ratio": round(fitted, 4),
                    "ratio_stderr": float(f"{fitted_err:.2g}"),
                    "ratio_error": round(fitted / ratio - 1, 4),
                    "ratio_z": round((fitted - ratio) / fitted_err, 2),  # the difference in standard errors
                    "axis_z": axis_z,
                    "error_kind": f.comparison.error,
                    "params": json.dumps({k: round(v, 5) for k, v in p.items()}),
                    "residual": round(f.residual, 5),
                    "noise_l2": round(f.comparison.overall["noise_l2"], 5),
                    "chi2_per_dof": round(f.comparison.overall["chi2_per_dof"], 3),
                    "fit_seconds": round(f.seconds, 1),
                    "simulation_seconds": round(sim_seconds, 1),
                }
            )
            print(
                f"{name}: {family:15s} ratio {plus_minus(fitted, fitted_err)} vs surface {ratio:.4f} "
                f"({100 * (fitted / ratio - 1):+.1f}%, z {rows[-1]['ratio_z']:+.1f}), axis {axis_text(rows[-1])} "
                f"vs {stats.rotation_deg:.1f} deg, residual {f.residual:.4f}",
                flush=True,
            )
            if family == "beckmann-aniso" and (rotation != 0 or noise in (0.1, 0.3)):
                cell = int(
                    np.argmin(np.abs(table.incident.theta_center - np.radians(39)) + table.incident.phi_center / 100)
                )
                title = f"brushed (noise {noise}, brushing {rotation:g} deg) vs fitted {family}"
                save(brdf_figure(table, cell, f.comparison, title), OUT / f"{name}_{family}.png")
    columns = {
        "noise alpha": lambda r: r["noise_alpha"],
        "brushing": lambda r: f"{r['brushing_deg']:g} deg",
        "surface alpha_x/alpha_y": lambda r: r["surface_ratio"],
        "surface axis": lambda r: f"{r['surface_axis_deg']:.1f} deg",
        "model": lambda r: r["model"],
        "fitted alpha_x": lambda r: plus_minus(r["alpha_x"], r["alpha_x_stderr"]),
        "fitted alpha_y": lambda r: plus_minus(r["alpha_y"], r["alpha_y_stderr"]),
        "fitted alpha_x/alpha_y": lambda r: plus_minus(r["ratio"], r["ratio_stderr"]),
        "ratio - surface": lambda r: f"{100 * r['ratio_error']:+.1f}% ({r['ratio_z']:+.1f} sigma)",
        "fitted axis": axis_text,
        "residual": lambda r: r["residual"],
        "noise": lambda r: r["noise_l2"],
    }
    beck = [r for r in rows if r["model"] == "beckmann-aniso"]
    worst = max(beck, key=lambda r: abs(r["ratio_error"]))
    significant = [r for r in beck if abs(r["ratio_z"]) > 3]
    verdict = (
        "none of the anisotropic Beckmann ratios differs from the surface's by more than 3 standard errors"
        if not significant
        else "anisotropic Beckmann ratios more than 3 standard errors from the surface's: "
        + "; ".join(
            f"noise {r['noise_alpha']:g}, brushing {r['brushing_deg']:g} deg: {100 * r['ratio_error']:+.1f}% "
            f"({r['ratio_z']:+.1f} sigma)"
            for r in significant
        )
    )
    text = [
        "# Anisotropy on brushed grooves",
        "",
        "Brushed surfaces 512 x 512: grooves of Beckmann roughness 0.3 across (correlation 8 samples across, "
        "128 along) plus isotropic noise (correlation 8 samples); single scattering, F = 1; Shirley-Chiu 8 x 8 "
        f"incident, 32 x 32 outgoing cells, {args.rays:,} rays per incident cell. Surface columns: moment-matched "
        "Beckmann roughness of the mesh's facet slopes along its principal axes (u: the axis nearer x). Fitted "
        f"values carry their standard error of the {rows[0]['error_kind']} kind (the material: from the spread "
        "of the table's groups of surface pieces, with the parameters' covariance for the ratio); each "
        "difference from the surface is also given in those errors (sigma). A table pooled over the mirrors "
        "of its axes (brushing along x) is the material's estimate, whose axis is x by symmetry: its fitted "
        "axis is 0 with no error, and the patch's slope axis (a few tenths of a degree off) is its own. "
        "Against independent surfaces the fitted roughness's surface error has been found about 1.6 times "
        "smaller than the spread "
        "(tests/test_surface_error.py), so a sigma here may overstate a difference's significance by that much.",
        "",
        markdown_table(rows, columns),
        "",
        f"Anisotropic Beckmann: largest ratio difference {100 * worst['ratio_error']:+.1f}% "
        f"({worst['ratio_z']:+.1f} sigma); {verdict}.",
        "",
        "Figures `brushed_*_beckmann-aniso.png` show the elongated lobe (table, fitted model, difference).",
    ]
    publish("anisotropy_study", rows, text)


if __name__ == "__main__":
    main()
