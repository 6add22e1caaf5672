"""Are the error bars honest? The spread between independent surfaces and ray seeds against what tables report.

Six independent Gaussian surfaces (512^2, 8 samples per correlation length,
300,000 rays per direction, collimated at theta_i 0 and 50 deg, Shirley-Chiu
32 x 32 receiver) for alpha 0.05, 0.3 and 1: the spread of f_ij between the
surfaces over the bins holding 90% of the lobe, against the mean reported
``/stderr_surface`` and ``/stderr``. For a right error bar, six samples give
a median ratio of about 0.93 (the median of sqrt(chi2_5 / 5)) and an RMS of
1. Then six ray seeds on one surface against ``/stderr``, which must stay
what it was: the error of this exact surface. Last, the models that made the
surfaces against tables that know their surface error: Beckmann alpha 0.3 on
16 realisations of 512^2 (relative L2 and chi2/dof at theta_i 0, 30 and 60 deg) and
the built-in default scene.

    python scripts/error_bars.py

Writes outputs/studies/error_bars.{csv,md}.
"""

from __future__ import annotations

import time

import numpy as np
from _study import markdown_table, publish

import gonio
from gonio import models

SURFACES = 6


def collimated(alpha: float, seed: int, ray_seed: int = 0) -> dict:
    return {
        "surface": {
            "generator": "gaussian",
            "resolution": 512,
            "correlation_length": 8 / 512,
            "alpha": alpha,
            "seed": seed,
        },
        "incident": {"scheme": "directions", "directions": [[0.0, 0.0], [50.0, 0.0]]},
        "receiver": {"resolution": 32},
        "simulation": {"rays_per_cell": 300_000, "seed": ray_seed},
    }


def ratios(tables, error: str):
    """Per direction: spread over the tables / their mean error of kind ``error``, over the lobe bins."""
    f = np.array([t.brdf[..., 0] for t in tables])
    s = np.array([t.errors(error)[..., 0] for t in tables])
    P = tables[0].outgoing.projected_solid_angle
    out = []
    for i in range(f.shape[1]):
        e = f[:, i].mean(0) * P
        order = np.argsort(-e)
        lobe = order[(np.cumsum(e[order]) - e[order]) < 0.9 * e.sum()]
        out.append(f[:, i].std(0, ddof=1)[lobe] / s[:, i].mean(0)[lobe])
    return out


def main() -> None:
    rows = []
    for alpha in (0.05, 0.3, 1.0):
        surfaces = [gonio.simulate(gonio.Scene.from_dict(collimated(alpha, seed, seed))) for seed in range(SURFACES)]
        seeds = [gonio.simulate(gonio.Scene.from_dict(collimated(alpha, 0, seed))) for seed in range(SURFACES)]
        for k, theta in enumerate((0, 50)):
            surface, mc, rays = ratios(surfaces, "surface")[k], ratios(surfaces, "mc")[k], ratios(seeds, "mc")[k]
            rows.append(
                {
                    "alpha": alpha,
                    "theta_i": theta,
                    "lobe_bins": len(surface),
                    "surfaces_over_stderr_surface_median": round(float(np.median(surface)), 3),
                    "surfaces_over_stderr_surface_rms": round(float(np.sqrt(np.mean(surface**2))), 3),
                    "surfaces_over_stderr_median": round(float(np.median(mc)), 3),
                    "ray_seeds_over_stderr_median": round(float(np.median(rays)), 3),
                    "ray_seeds_over_stderr_rms": round(float(np.sqrt(np.mean(rays**2))), 3),
                }
            )
            print(rows[-1], flush=True)
    models_rows = []
    raw = {
        "surface": {
            "generator": "gaussian",
            "resolution": 512,
            "correlation_length": 8 / 512,
            "alpha": 0.3,
            "realisations": 16,
        },
        "incident": {"scheme": "directions", "directions": [[0.0, 0.0], [30.0, 0.0], [60.0, 0.0]]},
        "receiver": {"resolution": 32},
        "simulation": {"rays_per_cell": 12_800_000},
    }
    began = time.perf_counter()
    table = gonio.simulate(gonio.Scene.from_dict(raw))
    seconds = time.perf_counter() - began
    c = gonio.compare.compare(table, models.MicrofacetBRDF(models.Beckmann(0.3)))
    for i, theta in enumerate((0, 30, 60)):
        models_rows.append(
            {
                "table": "16 realisations of 512^2, 12.8 M rays",
                "theta_i": theta,
                "relative_l2": round(float(c.relative_l2[i]), 4),
                "chi2_per_dof_surface": round(float(c.chi2[i] / c.dof[i]), 3),
                "seconds": round(seconds, 1),
            }
        )
    began = time.perf_counter()
    default = gonio.simulate(gonio.Scene.default())
    seconds = time.perf_counter() - began
    c = gonio.compare.compare(default, models.MicrofacetBRDF(models.Beckmann(0.3)))
    mc = gonio.compare.compare(default, models.MicrofacetBRDF(models.Beckmann(0.3)), error="mc")
    models_rows.append(
        {
            "table": "the default scene (64 incident cells)",
            "theta_i": "all",
            "relative_l2": round(c.overall["relative_l2"], 4),
            "chi2_per_dof_surface": round(c.overall["chi2_per_dof"], 3),
            "seconds": round(seconds, 1),
        }
    )
    print(models_rows, f"default with the Monte Carlo error: chi2/dof {mc.overall['chi2_per_dof']:.3f}", flush=True)
    columns = {k: (lambda r, k=k: r[k]) for k in rows[0]}
    summary = [
        "# Are the error bars honest?",
        "",
        f"{SURFACES} independent Gaussian surfaces per alpha (512^2, 8 samples per correlation length, 300,000 rays "
        "per direction, Shirley-Chiu 32 x 32): the spread of f_ij between them over the lobe bins (90% of the "
        "energy), over the mean reported error; and six ray seeds on one surface over /stderr. A right error bar "
        "gives a median near 0.93 and an RMS near 1 with six samples.",
        "",
        markdown_table(rows, columns),
        "",
        "## The generating model against tables that know their surface error",
        "",
        markdown_table(models_rows, {k: (lambda r, k=k: r[k]) for k in models_rows[0]}),
        "",
        f"The default scene against Beckmann 0.3 with its Monte Carlo error instead: chi2/dof "
        f"{mc.overall['chi2_per_dof']:.3f}.",
    ]
    publish("error_bars", rows, summary)


if __name__ == "__main__":
    main()
