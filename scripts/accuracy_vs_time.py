"""What accuracy costs in time: the error of a simulated table, its parts, and the price of each effect.

One base scene (Gaussian surface, Beckmann alpha 0.4, correlation length 8
samples, Shirley-Chiu 4 x 4 incident cells, single scattering, F = 1) and
the error separated into its sources:

- Monte Carlo noise: relative L2 distance to a 2,000,000-ray reference of
  the same surface, against rays per cell and wall time, for random and
  scrambled-Sobol rays;
- lookup (binning) error: ``table.eval`` (piecewise constant over cells)
  against the pointwise Beckmann-Smith BRDF of the surface's own alpha at
  random directions, against the resolution of both partitions (incident
  N x N, receiver 4N x 4N) at a fixed number of rays per bin;
- surface realisation noise: the spread of the error against Beckmann-Smith
  over five independent surfaces, against the number of correlation lengths per
  period (heightfield resolution at 8 samples per correlation length);

and a table of what each effect costs, in seconds and rays per second.

    python scripts/accuracy_vs_time.py

Writes outputs/accuracy_vs_time.csv, outputs/accuracy_vs_time.png and
outputs/accuracy_vs_time.md.
"""

from __future__ import annotations

import csv
import time
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

import gonio
from gonio import models
from gonio.plot import save

OUT = Path(__file__).resolve().parents[1] / "outputs"
ALPHA = 0.4
REFERENCE_RAYS = 2_000_000
SURFACES = 5  # independent realisations per heightfield resolution


def scene(resolution=256, rays=100_000, receiver=32, seed=0, simulation=None, effects=None, incident=4) -> dict:
    raw = {
        "surface": {
            "generator": "gaussian",
            "resolution": resolution,
            "correlation_length": 8 / resolution,
            "alpha": ALPHA,
            "seed": seed,
        },
        "incident": {"resolution": incident},
        "receiver": {"resolution": receiver},
        "simulation": {"rays_per_cell": rays, "seed": 1} | (simulation or {}),
    }
    if effects:
        raw["effects"] = effects
    return raw


def timed(raw: dict) -> tuple[gonio.BRDFTable, float]:
    began = time.perf_counter()
    table = gonio.simulate(gonio.Scene.from_dict(raw))
    return table, time.perf_counter() - began


def relative_l2(table: gonio.BRDFTable, reference: np.ndarray) -> float:
    w = table.incident.projected_solid_angle[:, None] * table.outgoing.projected_solid_angle[None, :]
    d = table.brdf[..., 0] - reference
    return float(np.sqrt(np.sum(w * d**2) / np.sum(w * reference**2)))


def noise_l2(table: gonio.BRDFTable, reference: np.ndarray) -> float:
    w = table.incident.projected_solid_angle[:, None] * table.outgoing.projected_solid_angle[None, :]
    return float(np.sqrt(np.sum(w * table.stderr[..., 0] ** 2) / np.sum(w * reference**2)))


def lookup_error(table: gonio.BRDFTable, model, n=400_000, seed=5) -> float:
    """Relative L2 of ``table.eval`` against ``model`` at directions drawn with density cos_i cos_o."""
    rng = np.random.default_rng(seed)

    def cosine(k):
        r, phi = np.sqrt(rng.random(k)), 2 * np.pi * rng.random(k)
        return np.stack([r * np.cos(phi), r * np.sin(phi), np.sqrt(1 - r * r)], -1)

    wi, wo = cosine(n), cosine(n)
    f, t = model.eval(wi, wo), table.eval(wi, wo)[:, 0]
    return float(np.sqrt(np.mean((t - f) ** 2) / np.mean(f**2)))


def surface_alpha(raw: dict) -> float:
    ax, ay = gonio.surface_stats(gonio.Scene.from_dict(raw).heightfield()).alpha
    return float(np.sqrt((ax**2 + ay**2) / 2))


def main() -> None:
    OUT.mkdir(exist_ok=True)
    rows = []

    # -- Monte Carlo noise against rays and time ------------------------------------------
    reference, ref_seconds = timed(scene(rays=REFERENCE_RAYS, simulation={"seed": 99}))
    ref = reference.brdf[..., 0]
    print(f"reference: {REFERENCE_RAYS:,} rays per cell in {ref_seconds:.1f} s", flush=True)
    for sampler, counts in (
        ("random", (12_500, 25_000, 50_000, 100_000, 200_000, 400_000)),
        ("sobol", tuple(16 * 2**k for k in range(10, 15))),
    ):
        for rays in counts:
            table, seconds = timed(scene(rays=rays, simulation={"sampler": sampler}))
            total = relative_l2(table, ref)
            floor = noise_l2(reference, ref)  # what the reference itself contributes
            rows.append(
                {
                    "study": "monte carlo",
                    "sampler": sampler,
                    "rays_per_cell": rays,
                    "receiver": 32,
                    "incident": 4,
                    "resolution": 256,
                    "seconds": round(seconds, 3),
                    "error": round(float(np.sqrt(max(total**2 - floor**2, 0))), 5),
                    "reported_error": round(noise_l2(table, ref), 5),
                    "what": "relative L2 to the reference, its own noise removed; reported: from the table's stderr",
                }
            )
            print(
                f"{sampler:6s} {rays:8,d} rays: error {rows[-1]['error']:.4f} "
                f"(reported {rows[-1]['reported_error']:.4f}) in {seconds:.2f} s",
                flush=True,
            )

    # -- lookup error against receiver resolution, rays per bin fixed ------------------------
    alpha = surface_alpha(scene())
    beckmann = models.MicrofacetBRDF(models.Beckmann(alpha))
    for incident in (2, 4, 8):
        receiver = 4 * incident
        rays = 250 * receiver * receiver  # ~250 rays per outgoing bin
        table, seconds = timed(scene(rays=rays, receiver=receiver, incident=incident))
        rows.append(
            {
                "study": "lookup",
                "sampler": "random",
                "rays_per_cell": rays,
                "receiver": receiver,
                "incident": incident,
                "resolution": 256,
                "seconds": round(seconds, 3),
                "error": round(lookup_error(table, beckmann), 5),
                "reported_error": round(noise_l2(table, table.brdf[..., 0]), 5),
                "what": "table.eval against pointwise Beckmann-Smith of the surface's alpha; reported: MC noise",
            }
        )
        print(f"incident {incident}, receiver {receiver}: lookup error {rows[-1]['error']:.4f} in {seconds:.2f} s")

    # -- surface realisation noise against correlation lengths per period ---------------------
    for resolution in (128, 256, 512):
        errors, seconds_all = [], 0.0
        for seed in range(SURFACES):
            raw = scene(resolution=resolution, rays=200_000, seed=seed)
            table, seconds = timed(raw)
            seconds_all += seconds
            fit = models.MicrofacetBRDF(models.Beckmann(surface_alpha(raw)))
            overall = gonio.compare.compare(table, fit).overall
            # the Monte Carlo part taken out: what the surface itself adds
            errors.append(np.sqrt(max(overall["relative_l2"] ** 2 - overall["noise_l2"] ** 2, 0.0)))
        rows.append(
            {
                "study": "realisation",
                "sampler": "random",
                "rays_per_cell": 200_000,
                "receiver": 32,
                "incident": 4,
                "resolution": resolution,
                "seconds": round(seconds_all / SURFACES, 3),
                "error": round(float(np.std(errors, ddof=1)), 5),
                "reported_error": round(float(np.mean(errors)), 5),
                "what": f"spread over {SURFACES} surfaces of the error against Beckmann-Smith, Monte Carlo part "
                f"removed ({resolution // 8} correlation lengths per period); reported: its mean",
            }
        )
        print(f"resolution {resolution}: errors {np.round(errors, 4)} in {seconds_all:.1f} s", flush=True)

    # -- what each effect costs ---------------------------------------------------------------
    effects = [
        ("baseline: mirror facets, F = 1, 1 channel, 1 bounce", {}, None),
        ("fresnel dielectric", {}, {"fresnel": "dielectric", "ior": 1.5}),
        ("fresnel conductor, 1 channel", {}, {"fresnel": "conductor", "ior": [0.27, 2.78]}),
        ("conductor Au, 3 channels (rgb)", {}, {"fresnel": "conductor", "material": "Au"}),
        (
            "conductor Au, 31 channels",
            {},
            {"fresnel": "conductor", "material": "Au", "channels": [float(w) for w in range(400, 701, 10)]},
        ),
        ("2 bounces", {"max_bounces": 2}, None),
        ("8 bounces", {"max_bounces": 8}, None),
        ("lambertian facets, 8 bounces", {"max_bounces": 8}, {"facet": "lambertian", "albedo": 0.8}),
        (
            "dielectric transmission, 8 bounces",
            {"max_bounces": 8},
            {"fresnel": "dielectric", "ior": 1.5, "transmission": True},
        ),
    ]
    cost = []
    for name, simulation, eff in effects:
        table, seconds = timed(scene(rays=200_000, simulation=simulation, effects=eff))
        rays = int(table.stats["rays"].sum())
        cost.append(
            {
                "effect": name,
                "seconds": round(seconds, 2),
                "rays_per_second": round(rays / seconds),
                "segments_per_ray": round(float(table.stats["segments"].sum()) / rays, 3),
            }
        )
        print(f"{name}: {seconds:.2f} s, {rays / seconds / 1e6:.3f} M rays/s", flush=True)

    with open(OUT / "accuracy_vs_time.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    _figure(rows)
    _summary(rows, cost, ref_seconds)
    print(f"wrote {OUT / 'accuracy_vs_time.csv'}, .png and .md")


def _figure(rows: list[dict]) -> None:
    fig = Figure(figsize=(15, 4.6), layout="constrained")
    ax_t, ax_b, ax_r = fig.subplots(1, 3)
    for sampler, marker in (("random", "o"), ("sobol", "s")):
        pts = [r for r in rows if r["study"] == "monte carlo" and r["sampler"] == sampler]
        t, e = np.array([r["seconds"] for r in pts]), np.array([r["error"] for r in pts])
        ax_t.loglog(t, e, marker + "-", label=f"{sampler}: error against the reference")
        ax_t.loglog(t, [r["reported_error"] for r in pts], marker + ":", mfc="none", label=f"{sampler}: reported")
    t = np.array([r["seconds"] for r in rows if r["study"] == "monte carlo"])
    e0 = rows[0]["error"] * np.sqrt(rows[0]["seconds"])
    ax_t.loglog(np.sort(t), e0 / np.sqrt(np.sort(t)), "k--", lw=0.8, label="slope -1/2")
    ax_t.set(xlabel="wall time (s, 16 incident cells)", ylabel="relative L2 error", title="Monte Carlo noise")
    ax_t.legend(fontsize=7)
    pts = [r for r in rows if r["study"] == "lookup"]
    ax_b.loglog([r["incident"] for r in pts], [r["error"] for r in pts], "o-", label="table.eval vs Beckmann-Smith")
    ax_b.loglog(
        [r["incident"] for r in pts],
        [r["reported_error"] for r in pts],
        "o:",
        mfc="none",
        label="Monte Carlo part (~250 rays per bin)",
    )
    ax_b.set(
        xlabel="incident resolution N (N x N cells; receiver 4N x 4N)",
        ylabel="relative L2 error",
        title="lookup error (nearest cell)",
    )
    ax_b.legend(fontsize=7)
    pts = [r for r in rows if r["study"] == "realisation"]
    ax_r.loglog([r["resolution"] // 8 for r in pts], [r["error"] for r in pts], "o-", label="spread over surfaces")
    ax_r.loglog(
        [r["resolution"] // 8 for r in pts],
        [r["reported_error"] for r in pts],
        "s:",
        mfc="none",
        label="mean error against Beckmann-Smith",
    )
    ax_r.set(xlabel="correlation lengths per period", ylabel="relative L2 error", title="surface realisation")
    ax_r.legend(fontsize=7)
    save(fig, OUT / "accuracy_vs_time.png")


def _summary(rows: list[dict], cost: list[dict], ref_seconds: float) -> None:
    def table(items: list[dict], keys: list[str]) -> list[str]:
        lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
        return lines + ["| " + " | ".join("n/a" if r[k] is None else str(r[k]) for k in keys) + " |" for r in items]

    keys = [
        "study",
        "sampler",
        "rays_per_cell",
        "incident",
        "receiver",
        "resolution",
        "seconds",
        "error",
        "reported_error",
    ]
    text = [
        "# What accuracy costs in time",
        "",
        f"Gaussian surface, Beckmann alpha {ALPHA}, 8 samples per correlation length; Shirley-Chiu 4 x 4 incident "
        f"cells, single scattering, F = 1; {REFERENCE_RAYS:,}-ray reference in {ref_seconds:.1f} s. "
        "Errors are projected-weighted relative L2 (DESIGN §3 weights).",
        "",
        "- monte carlo: error against the reference (its own noise removed) and the error the table reports "
        "from its stderr, against rays per cell and wall time, random and scrambled Sobol rays;",
        "- lookup: `table.eval` (nearest cell, no interpolation) against the pointwise Beckmann-Smith BRDF of the "
        "surface's slope alpha, against the resolution of both partitions, with ~250 rays per bin;",
        f"- realisation: spread over {SURFACES} independent surfaces of the error against Beckmann-Smith with "
        "the Monte Carlo part removed (reported_error: its mean), against heightfield resolution at 8 samples "
        "per correlation length.",
        "",
        *table(rows, keys),
        "",
        "## What each effect costs (200,000 rays per cell, 16 cells)",
        "",
        *table(cost, ["effect", "seconds", "rays_per_second", "segments_per_ray"]),
        "",
        "Produced by `python scripts/accuracy_vs_time.py`; the figure is `accuracy_vs_time.png`.",
    ]
    (OUT / "accuracy_vs_time.md").write_text("\n".join(text) + "\n")


if __name__ == "__main__":
    main()
