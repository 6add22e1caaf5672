"""Are the pooled error bars honest? Independent surfaces against the stated surface error, pooled and not.

For each alpha, ``--surfaces`` independent Gaussian surfaces (other seeds of the
same process: 256^2, 8 samples per correlation length) are traced on the
default scene's outgoing cells (Shirley-Chiu 32 x 32) from the incident
cells of a Shirley-Chiu 11 x 11 grid at theta_i = 0 and 46.7 deg (its
[incident] theta picks the pole cell, then the ring of cells at 46.7 deg,
every image of each other), with the table pooled over the material's
symmetries (the default) and, from the same rays, each bin alone
(``/unpooled``). In one incident cell of each, over the bins that hold 90% of the reflected energy:
the spread of f_ij between the surfaces over the root mean square of the
stated surface error, sqrt(mean var / mean stderr^2). An honest error bar
gives 1 (the spread's own error over K surfaces is about 1 / sqrt(2 (K - 1))
per bin, far less over the bins); [0.8, 1.25] is the target. Also: how far
pooled and unpooled tables of one surface differ, in units of their errors
(the unpooled one's error: the pooled estimate is the better one).

    python scripts/pooling_check.py [--surfaces 8] [--rays 100000] [--realisations 1]

Writes outputs/studies/pooling_check.md and .csv.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _study import markdown_table, publish

import gonio


def scene(alpha: float, seed: int, rays: int, realisations: int, theta: list[float]) -> gonio.Scene:
    raw = gonio.Scene.default().to_dict()
    raw["surface"] |= {"alpha": alpha, "seed": seed, "realisations": realisations}
    raw["incident"] |= {"resolution": 11, "theta": theta}
    raw["simulation"] |= {"rays_per_cell": rays, "seed": seed}
    return gonio.Scene.from_dict(raw)


def lobe(f: np.ndarray, P: np.ndarray, mass: float = 0.9) -> np.ndarray:
    """The bins holding ``mass`` of the energy of ``f (n_out,)``."""
    e = f * P
    order = np.argsort(-e)
    before = np.cumsum(e[order]) - e[order]
    keep = np.zeros(len(f), bool)
    keep[order[before < mass * e.sum()]] = True
    return keep


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--surfaces", type=int, default=8)
    ap.add_argument("--rays", type=int, default=100_000)
    ap.add_argument("--realisations", type=int, default=1)
    ap.add_argument("--alphas", default="0.05,0.3,1.0")
    args = ap.parse_args()
    rows = []
    for alpha in (float(a) for a in args.alphas.split(",")):
        for theta_range in ([0.0, 1.0], [46.0, 48.0]):
            tables, began = [], time.perf_counter()
            for k in range(args.surfaces):
                tables.append(gonio.simulate(scene(alpha, 1000 + k, args.rays, args.realisations, theta_range)))
            seconds = (time.perf_counter() - began) / args.surfaces
            t0 = tables[0]
            P = t0.outgoing.projected_solid_angle
            i = int(np.flatnonzero(t0.stats["done"])[0])
            row = {"alpha": alpha, "theta_i_deg": round(float(np.degrees(t0.incident.theta_center[i])), 1), "cell": i}
            mean = np.mean([t.brdf[i, :, 0] for t in tables], axis=0)
            bins = lobe(mean, P)
            for name, get in (("pooled", lambda t: t), ("unpooled", None)):
                if get is None:
                    f = np.stack([t.unpooled["brdf"][i, :, 0] for t in tables])
                    s = np.stack([t.unpooled["stderr_surface"][i, :, 0] for t in tables])
                else:
                    f = np.stack([t.brdf[i, :, 0] for t in tables])
                    s = np.stack([t.stderr_surface[i, :, 0] for t in tables])
                spread = f[:, bins].var(axis=0, ddof=1).mean()
                stated = (s[:, bins] ** 2).mean()
                row[f"{name}_spread_over_stated"] = round(float(np.sqrt(spread / stated)), 3)
                row[f"{name}_relative_error"] = round(float(np.sqrt(stated) / mean[bins].mean()), 4)
            z = []
            for t in tables:
                s_u = t.unpooled["stderr_surface"][i, bins, 0]
                d = (t.brdf[i, bins, 0] - t.unpooled["brdf"][i, bins, 0])[s_u > 0]
                z.append(d / s_u[s_u > 0])
            z = np.concatenate(z)
            row["pooled_minus_unpooled_rms_z"] = round(float(np.sqrt(np.mean(np.square(z)))), 3)
            row["bins"] = int(bins.sum())
            row["seconds_per_table"] = round(seconds, 1)
            rows.append(row)
            print(row, flush=True)
    columns = {
        "alpha": lambda r: r["alpha"],
        "theta_i": lambda r: r["theta_i_deg"],
        "pooled: spread / stated": lambda r: r["pooled_spread_over_stated"],
        "pooled: relative error": lambda r: f"{r['pooled_relative_error']:.2%}",
        "unpooled: spread / stated": lambda r: r["unpooled_spread_over_stated"],
        "unpooled: relative error": lambda r: f"{r['unpooled_relative_error']:.2%}",
        "rms (pooled - unpooled) / unpooled error": lambda r: r["pooled_minus_unpooled_rms_z"],
        "bins": lambda r: r["bins"],
    }
    summary = [
        "# Pooled error bars against independent surfaces",
        "",
        f"{args.surfaces} independent surfaces per alpha, {args.rays:,} rays per cell, "
        f"{args.realisations} realisation(s); spread of f_ij between surfaces over the stated surface error "
        "(lobe bins, 90% of the energy), pooled over the material's symmetries and each bin alone.",
        "",
        markdown_table(rows, columns),
    ]
    publish("pooling_check", rows, summary)
    print("\n".join(summary))


if __name__ == "__main__":
    main()
