"""What accuracy costs in time, honestly: the error against the analytic truth, against wall time.

A Gaussian surface of Beckmann alpha 0.3 (8 samples per correlation length),
single scattering, F = 1, collimated incidence at theta_i 0, 30 and 60 deg,
where Beckmann-Smith is the surface's own BRDF (scripts/smith_validation.py),
on a Shirley-Chiu 16 x 16 receiver. Every table is measured against the
truth, Beckmann-Smith alpha 0.3 projected onto its cells, as a relative L2
error (weighted by projected solid angle, over the three directions): what
a user of the table is really off by. Beside it, the error the table
reports (``/stderr_surface``, Monte Carlo included) and its Monte Carlo part
alone (``/stderr``).

The grid: rays per direction x realisations x the period's size (16, 32
and 64 correlation lengths at the same sampling), each point traced once,
its wall time measured. The Monte Carlo curve (one surface, error against a
high-ray table of the same surface) stays as one line: it falls as
1/sqrt(time) to zero, while the error against the truth stops at what one
patch of surface allows. The cheapest point that reaches 5%, 2% and 1% is
picked out. Last, a table of what each effect costs in seconds and rays/s.

    python scripts/accuracy_vs_time.py [--quick]

Writes outputs/accuracy_vs_time.{csv,png,md}.
"""

from __future__ import annotations

import argparse
import csv
import time
import warnings
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

import gonio
from gonio import models
from gonio.plot import save
from gonio.run import SurfaceWarning

OUT = Path(__file__).resolve().parents[1] / "outputs"
ALPHA = 0.3
THETAS = (0.0, 30.0, 60.0)
SAMPLES = 8  # per correlation length
TARGETS = (0.05, 0.02, 0.01)
EFFECT_RAYS = 800_000  # per direction, for the table of what each effect costs


def scene(lengths: int = 32, realisations: int = 1, rays: int = 100_000, seed: int = 0, **simulation) -> dict:
    resolution = lengths * SAMPLES
    return {
        "surface": {
            "generator": "gaussian",
            "resolution": resolution,
            "correlation_length": SAMPLES / resolution,
            "alpha": ALPHA,
            "realisations": realisations,
            "seed": seed,
        },
        "incident": {"scheme": "directions", "directions": [[t, 0.0] for t in THETAS]},
        "receiver": {"resolution": 16},
        "simulation": {"rays_per_cell": rays, "seed": 1, **simulation},
    }


def timed(raw: dict) -> tuple[gonio.BRDFTable, float]:
    began = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SurfaceWarning)  # small periods without blocks: measured here on purpose
        table = gonio.simulate(gonio.Scene.from_dict(raw))
    return table, time.perf_counter() - began


def l2(table: gonio.BRDFTable, values: np.ndarray, reference: np.ndarray) -> float:
    """Relative L2 of ``values`` about ``reference`` over all directions and bins, P_j-weighted."""
    P = table.outgoing.projected_solid_angle
    return float(np.sqrt(np.sum((values - reference) ** 2 @ P) / np.sum(reference**2 @ P)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a smaller grid (about a minute)")
    args = ap.parse_args()
    OUT.mkdir(exist_ok=True)
    rays_grid = (25_000, 100_000, 400_000) if args.quick else (25_000, 100_000, 400_000, 1_600_000)
    realisations_grid = (1, 4, 16) if args.quick else (1, 4, 16, 64)
    lengths_grid = (16, 32) if args.quick else (16, 32, 64)
    truth = None
    rows = []
    for lengths in lengths_grid:
        for realisations in realisations_grid:
            for rays in rays_grid:
                if rays < 1_000 * realisations:
                    continue
                table, seconds = timed(scene(lengths, realisations, rays))
                if truth is None:
                    beckmann = models.MicrofacetBRDF(models.Beckmann(ALPHA))
                    truth = gonio.compare.project_converged(beckmann, table.incident, table.outgoing).values
                f = table.brdf[..., 0]
                reported = l2(table, f + table.stderr_surface[..., 0], f) if table.has_surface_error else None
                rows.append(
                    {
                        "study": "honest",
                        "correlation_lengths": lengths,
                        "realisations": realisations,
                        "rays_per_direction": rays,
                        "seconds": round(seconds, 2),
                        "error_vs_truth": round(l2(table, f, truth), 5),
                        "reported_error": None if reported is None else round(reported, 5),
                        "monte_carlo_part": round(l2(table, f + table.stderr[..., 0], f), 5),
                    }
                )
                r = rows[-1]
                print(
                    f"{lengths:3d} l, {realisations:3d} realisations, {rays:9,d} rays: error {r['error_vs_truth']:.4f} "
                    f"(reported {r['reported_error']}, Monte Carlo {r['monte_carlo_part']:.4f}) in {seconds:.1f} s",
                    flush=True,
                )
    # -- the Monte Carlo curve: one surface, against a high-ray table of the same surface ------------------
    raw = scene(rays=4 * rays_grid[-1])
    raw["simulation"]["seed"] = 99  # other rays, the same surface
    reference, _ = timed(raw)
    for rays in rays_grid:
        table, seconds = timed(scene(rays=rays))
        own = l2(reference, reference.brdf[..., 0] + reference.stderr[..., 0], reference.brdf[..., 0])
        error = l2(table, table.brdf[..., 0], reference.brdf[..., 0])
        rows.append(
            {
                "study": "monte carlo",
                "correlation_lengths": 32,
                "realisations": 1,
                "rays_per_direction": rays,
                "seconds": round(seconds, 2),
                "error_vs_truth": round(float(np.sqrt(max(error**2 - own**2, 0.0))), 5),  # vs the same surface
                "reported_error": None,
                "monte_carlo_part": round(l2(table, table.brdf[..., 0] + table.stderr[..., 0], table.brdf[..., 0]), 5),
            }
        )
    cost = effect_costs(EFFECT_RAYS)
    with open(OUT / "accuracy_vs_time.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    _figure(rows)
    _summary(rows, cost)
    print(f"wrote {OUT / 'accuracy_vs_time.csv'}, .png and .md")


def effect_costs(rays: int) -> list[dict]:
    """Seconds and rays per second of each effect on the 32-length surface."""
    effects = [
        ("baseline: mirror facets, F = 1, 1 channel, 1 bounce", {}, None),
        ("fresnel dielectric", {}, {"fresnel": "dielectric", "ior": 1.5}),
        ("conductor Au, 3 channels (rgb)", {}, {"fresnel": "conductor", "material": "Au"}),
        ("8 bounces", {"max_bounces": 8}, None),
        ("lambertian facets, 8 bounces", {"max_bounces": 8}, {"facet": "lambertian", "albedo": 0.8}),
        (
            "dielectric transmission, 8 bounces",
            {"max_bounces": 8},
            {"fresnel": "dielectric", "ior": 1.5, "transmission": True},
        ),
        ("16 realisations", {}, None),
    ]
    out = []
    for name, simulation, eff in effects:
        raw = scene(realisations=16 if "realisations" in name else 1, rays=rays, **simulation)
        if eff:
            raw["effects"] = eff
        table, seconds = timed(raw)
        total = int(table.stats["rays"].sum())
        out.append(
            {
                "effect": name,
                "seconds": round(seconds, 2),
                "rays_per_second": round(total / seconds),
                "segments_per_ray": round(float(table.stats["segments"].sum()) / total, 3),
            }
        )
        print(f"{name}: {seconds:.2f} s, {total / seconds / 1e6:.3f} M rays/s", flush=True)
    return out


def cheapest(rows: list[dict], target: float) -> dict | None:
    reached = [r for r in rows if r["study"] == "honest" and r["error_vs_truth"] <= target]
    return min(reached, key=lambda r: r["seconds"]) if reached else None


def _figure(rows: list[dict]) -> None:
    fig = Figure(figsize=(11, 4.6), layout="constrained")
    ax, ax_r = fig.subplots(1, 2)
    honest = [r for r in rows if r["study"] == "honest"]
    counts = sorted({r["realisations"] for r in honest})
    for lengths, marker in zip(sorted({r["correlation_lengths"] for r in honest}), "osD^", strict=False):
        for realisations in counts:
            pts = [r for r in honest if r["correlation_lengths"] == lengths and r["realisations"] == realisations]
            ax.loglog(
                [r["seconds"] for r in pts],
                [r["error_vs_truth"] for r in pts],
                marker + "-",
                color=f"C{counts.index(realisations)}",
                ms=4,
                lw=0.8,
                label=f"{lengths} l, {realisations} real.",
            )
    mc = [r for r in rows if r["study"] == "monte carlo"]
    ax.loglog(
        [r["seconds"] for r in mc],
        [r["error_vs_truth"] for r in mc],
        "k--",
        lw=1.5,
        label="Monte Carlo alone (one surface, vs itself)",
    )
    for t in TARGETS:
        ax.axhline(t, color="0.7", lw=0.6)
    ax.set(
        xlabel="wall time (s, 3 directions)",
        ylabel="relative L2 error against Beckmann-Smith",
        title=f"error of the material, alpha {ALPHA}",
    )
    ax.legend(fontsize=6, ncol=2)
    have = [r for r in honest if r["reported_error"] is not None]
    ax_r.loglog([r["reported_error"] for r in have], [r["error_vs_truth"] for r in have], "o", mfc="none")
    lim = [min(r["reported_error"] for r in have) * 0.8, max(r["error_vs_truth"] for r in have) * 1.2]
    ax_r.loglog(lim, lim, "k:", lw=0.8, label="error = reported")
    ax_r.loglog(
        [r["monte_carlo_part"] for r in honest],
        [r["error_vs_truth"] for r in honest],
        "x",
        ms=4,
        color="C3",
        label="against the Monte Carlo part alone",
    )
    ax_r.set(xlabel="error the table reports (relative L2)", ylabel="error against the truth", title="honesty")
    ax_r.legend(fontsize=7)
    save(fig, OUT / "accuracy_vs_time.png")


def _summary(rows: list[dict], cost: list[dict]) -> None:
    def table(items: list[dict], keys: list[str]) -> list[str]:
        lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
        return lines + ["| " + " | ".join("n/a" if r[k] is None else str(r[k]) for k in keys) + " |" for r in items]

    keys = [
        "study",
        "correlation_lengths",
        "realisations",
        "rays_per_direction",
        "seconds",
        "error_vs_truth",
        "reported_error",
        "monte_carlo_part",
    ]
    best = []
    for t in TARGETS:
        r = cheapest(rows, t)
        best.append(
            f"- {t:.0%}: "
            + (
                "not reached on this grid"
                if r is None
                else f"{r['realisations']} realisations of {r['correlation_lengths']} correlation lengths, "
                f"{r['rays_per_direction']:,} rays per direction: {r['error_vs_truth']:.2%} in {r['seconds']} s"
            )
        )
    honest = [r for r in rows if r["study"] == "honest" and r["reported_error"]]
    ratio = np.array([r["error_vs_truth"] / r["reported_error"] for r in honest])
    text = [
        "# What accuracy costs in time",
        "",
        f"Gaussian surface, Beckmann alpha {ALPHA}, {SAMPLES} samples per correlation length, single scattering, "
        f"F = 1; collimated incidence at theta_i {', '.join(f'{t:g}' for t in THETAS)} deg; Shirley-Chiu 16 x 16 "
        "receiver. error_vs_truth: relative L2 error (P-weighted) of the table against Beckmann-Smith projected "
        "onto its cells; reported_error: what /stderr_surface says it is; monte_carlo_part: what /stderr says. "
        "The 'monte carlo' rows are one surface against a high-ray table of the same surface (its own noise "
        "taken out): the curve of rays alone.",
        "",
        "## The cheapest way to",
        "",
        *best,
        "",
        f"Error against the truth over the error the table reports: median {np.median(ratio):.2f} "
        f"({ratio.min():.2f} to {ratio.max():.2f}) over {len(ratio)} tables with a surface error; against the "
        f"Monte Carlo part alone it is {np.median([r['error_vs_truth'] / r['monte_carlo_part'] for r in honest]):.1f} "
        "times larger (median).",
        "",
        *table(rows, keys),
        "",
        f"## What each effect costs ({EFFECT_RAYS:,} rays per direction, 3 directions)",
        "",
        *table(cost, ["effect", "seconds", "rays_per_second", "segments_per_ray"]),
        "",
        "Produced by `python scripts/accuracy_vs_time.py`; the figure is `accuracy_vs_time.png`.",
    ]
    (OUT / "accuracy_vs_time.md").write_text("\n".join(text) + "\n")


if __name__ == "__main__":
    main()
