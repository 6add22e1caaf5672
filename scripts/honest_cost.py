"""What an honest error costs: seconds and raw-embreex-ray equivalents for a full table within 5%, 2%, 1%.

The material: the default scene's Gaussian process (alpha 0.3, 256^2, 8
samples per correlation length, single scattering), on the full 64 x 1024
Shirley-Chiu table. The truth: Beckmann-Smith (uncorrelated) of alpha 0.3,
projected onto the cells (``gonio.compare``). For each budget (realisations x
rays per cell) the table is simulated pooled over the material's symmetries
(the default) and each bin alone (``/unpooled``, the same rays); the figure is
the worst relative L2 over the incident cells with theta_i <= 60 deg, and the
chi2/dof in units of the stated surface error (near 1 when the error is
honest and the model right). The raw embreex rate on the scene's own mesh and
primary rays, measured in the same run, turns seconds into ray equivalents.

    python scripts/honest_cost.py [--budgets 4x100000,8x200000,8x400000,16x800000]

Writes outputs/studies/honest_cost.md and .csv.

With ``--preset heightfields/brushed_aluminium.toml`` (no truth to compare
with): the preset's full table, traced once on ``--realisations`` surfaces,
and the cost of a 2% honest error there, pooled and not: the largest
relative surface error over the bins holding 90% of each cell's energy, and
the time it would take to bring it to 2% (the surface error falls as
1/sqrt(surface traced): realisations x (error / 2%)^2 at the same rays per
realisation). Writes outputs/studies/honest_cost_<preset>.json.
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np
from _study import OUT, markdown_table, publish
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh

import gonio
from gonio import compare, models
from gonio.estimate import relative_error
from gonio.mesh import build_tile
from gonio.rays import primary_rays
from gonio.threads import resolve_threads

TARGETS = (0.05, 0.02, 0.01)


def scene(realisations: int, rays: int) -> gonio.Scene:
    raw = gonio.Scene.default().to_dict()
    raw["surface"]["realisations"] = realisations
    raw["simulation"]["rays_per_cell"] = rays
    return gonio.Scene.from_dict(raw)


def raw_embreex_rate(s: gonio.Scene, rays: int = 200_000) -> float:
    """Primary rays per second through embreex alone on the scene's mesh, every core (best of 3)."""
    tile = build_tile(s.heightfield())
    raw = rtcore_scene.EmbreeScene(robust=True)
    TriangleMesh(raw, np.ascontiguousarray(tile.mesh.vertices, np.float32), tile.mesh.faces.astype(np.int32))
    incident = s.incident_partition()
    streams = np.random.SeedSequence(0).spawn(incident.n)
    od = [primary_rays(tile, incident, i, rays, np.random.default_rng(streams[i])) for i in range(incident.n)]
    od = [(o.astype(np.float32), d.astype(np.float32)) for o, d in od]
    raw.run(*(a[:1000] for a in od[0]))
    best = float("inf")
    with ThreadPoolExecutor(resolve_threads(0)) as pool:
        for _ in range(3):
            t0 = time.perf_counter()
            list(pool.map(lambda p: raw.run(*p), od))
            best = min(best, time.perf_counter() - t0)
    return incident.n * rays / best


def preset_cost(path: str, realisations: int, target: float = 0.02) -> dict:
    """The cost of a ``target`` honest error on a preset's full table, pooled and each bin alone (see docstring)."""
    raw = gonio.Scene.from_toml(path).to_dict()
    raw["surface"]["realisations"] = realisations
    s = gonio.Scene.from_dict(raw)
    gonio.simulate(gonio.Scene.from_dict(raw | {"simulation": raw["simulation"] | {"rays_per_cell": 1000}}))
    t0 = time.perf_counter()
    table = gonio.simulate(s)
    seconds = time.perf_counter() - t0
    rate = raw_embreex_rate(s)
    P = table.outgoing.projected_solid_angle
    row = {"preset": path, "realisations": realisations, "rays_per_cell": raw["simulation"]["rays_per_cell"]}
    row |= {"seconds": round(seconds, 1), "raw_embreex_rays_per_s": round(rate), "pooling": table.pooling}
    u = table.unpooled
    for name, f, e in (
        ("pooled", table.brdf, table.stderr_surface),
        ("unpooled", u.get("brdf", table.brdf), u.get("stderr_surface", table.stderr_surface)),
    ):
        worst = float(np.nanmax(relative_error(f, e, P)))
        need = realisations * (worst / target) ** 2
        row[f"{name}_worst_surface_error"] = round(worst, 4)
        row[f"{name}_realisations_for_target"] = round(need, 1)
        row[f"{name}_seconds_for_target"] = round(seconds * need / realisations, 1)
        row[f"{name}_raw_ray_equivalents_M_for_target"] = round(seconds * need / realisations * rate / 1e6, 1)
    print(row, flush=True)
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / f"honest_cost_{Path(path).stem}.json").write_text(json.dumps(row, indent=2))
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", help="a scene file: the cost of 2%% honest error on its full table")
    ap.add_argument("--realisations", type=int, default=2, help="with --preset: surfaces traced")
    ap.add_argument("--budgets", default="4x100000,8x200000,8x400000,16x800000", help="realisations x rays per cell")
    ap.add_argument("--alpha", type=float, default=0.3)
    args = ap.parse_args()
    if args.preset:
        preset_cost(args.preset, args.realisations)
        return
    truth = models.MicrofacetBRDF(models.Beckmann(args.alpha))
    rows = []
    for budget in args.budgets.split(","):
        N, rays = (int(v) for v in budget.split("x"))
        s = scene(N, rays)
        gonio.simulate(scene(1, 1000))  # numba's cache and imports, outside the timing
        t0 = time.perf_counter()
        table = gonio.simulate(s)
        seconds = time.perf_counter() - t0
        rate = raw_embreex_rate(s)
        theta = np.degrees(table.incident.theta_center)
        cells = theta <= 60
        row = {"realisations": N, "rays_per_cell": rays, "seconds": round(seconds, 1)}
        row["raw_embreex_rays_per_s"] = round(rate)
        row["raw_ray_equivalents_M"] = round(seconds * rate / 1e6, 1)
        pooled = compare.compare(table, truth)
        u = table.unpooled
        alone = replace(table, brdf=u["brdf"], stderr=u["stderr"], stderr_surface=u["stderr_surface"], pooling={})
        unpooled = compare.compare(alone, truth, values=pooled.model_values)
        for name, c in (("pooled", pooled), ("unpooled", unpooled)):
            row[f"{name}_worst_l2"] = round(float(np.nanmax(c.relative_l2[cells])), 4)
            row[f"{name}_median_l2"] = round(float(np.nanmedian(c.relative_l2[cells])), 4)
            row[f"{name}_chi2_per_dof"] = round(float(np.nansum(c.chi2[cells]) / np.sum(c.dof[cells])), 3)
        rows.append(row)
        print(row, flush=True)
    columns = {
        "realisations x rays per cell": lambda r: f"{r['realisations']} x {r['rays_per_cell']:,}",
        "seconds": lambda r: r["seconds"],
        "raw-embreex M ray equivalents": lambda r: r["raw_ray_equivalents_M"],
        "pooled: worst L2": lambda r: f"{r['pooled_worst_l2']:.2%}",
        "median": lambda r: f"{r['pooled_median_l2']:.2%}",
        "chi2/dof": lambda r: r["pooled_chi2_per_dof"],
        "unpooled: worst L2": lambda r: f"{r['unpooled_worst_l2']:.2%}",
        "median ": lambda r: f"{r['unpooled_median_l2']:.2%}",
        "chi2/dof ": lambda r: r["unpooled_chi2_per_dof"],
    }
    lines = [
        "# What an honest error costs: the full 64 x 1024 table",
        "",
        f"Gaussian alpha {args.alpha}, 256^2, 8 samples per correlation length, single scattering; worst and median "
        "relative L2 against Beckmann-Smith over the incident cells with theta_i <= 60 deg; chi2/dof in units of the "
        "stated surface error. Pooled over the material's 8 symmetries (the default) and each bin alone, same rays, "
        "on 2 cores.",
        "",
        markdown_table(rows, columns),
    ]
    lines.append("")
    for target in TARGETS:
        for name in ("pooled", "unpooled"):
            ok = [r for r in rows if r[f"{name}_worst_l2"] <= target]
            best = min(ok, key=lambda r: r["seconds"]) if ok else None
            lines.append(
                f"- within {target:.0%}, {name}: "
                + (
                    f"{best['seconds']} s ({best['raw_ray_equivalents_M']} M raw-embreex rays), "
                    f"{best['realisations']} x {best['rays_per_cell']:,}"
                    if best
                    else "not reached by these budgets"
                )
            )
    publish("honest_cost", rows, lines)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
