"""Pipeline throughput against raw Embree on the same mesh, in one run.

All timings use the same thread count, the same 512 x 512 mesh and the same
primary rays (drawn from the streams gonio.simulate uses):

  raw embreex  : embreex intersection of every incident cell's primary rays
                 (facet index only, the cheapest full query), no gonio code;
  tracing      : gonio's per-cell worker (trace_cell: sampling, wrap tracing,
                 reflection, binning) on an Embree scene built beforehand;
  end to end   : gonio.simulate, which also builds the heightfield and the mesh
                 and uploads it to Embree.

Throughput is segments per second: every query sent to Embree (primary,
wrapped and reflected rays). The ratios are pipeline segments/s over raw rays/s on the same rays in the
same (spatially coherent) order; the rate on the same rays shuffled is printed
for context only.

    python scripts/bench.py [--resolution 512] [--incident 8] [--rays 100000] [--threads 0] [--bounces 1]
"""

from __future__ import annotations

import argparse
import os
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

import gonio
from gonio.mesh import build_tile
from gonio.simulate import primary_rays, resolve_threads, trace_cell
from gonio.tracer import Tracer


def interleaved_best(repeat, *fns):
    """Shortest wall time of each function over ``repeat`` rounds, run in turn, and their last results.

    Interleaving keeps drift in the machine's speed out of the ratios.
    """
    best, out = [float("inf")] * len(fns), [None] * len(fns)
    for _ in range(repeat):
        for k, fn in enumerate(fns):
            start = time.perf_counter()
            out[k] = fn()
            best[k] = min(best[k], time.perf_counter() - start)
    return best, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolution", type=int, default=512, help="heightfield samples per side")
    ap.add_argument("--incident", type=int, default=8, help="shirley-chiu N of the incident side")
    ap.add_argument("--rays", type=int, default=100_000, help="rays per incident cell")
    ap.add_argument("--threads", type=int, default=0, help="0 = all cores")
    ap.add_argument("--bounces", type=int, default=1, help="max_bounces")
    ap.add_argument("--repeat", type=int, default=3, help="best of this many timings")
    args = ap.parse_args()
    threads = resolve_threads(args.threads)
    scene = gonio.Scene.from_dict(
        {
            "surface": {
                "generator": "gaussian",
                "resolution": args.resolution,
                "correlation_length": 8 / args.resolution,
                "alpha": 0.4,
            },
            "incident": {"scheme": "shirley-chiu", "resolution": args.incident},
            "receiver": {"scheme": "shirley-chiu", "resolution": 32},
            "simulation": {"rays_per_cell": args.rays, "max_bounces": args.bounces, "threads": threads},
        }
    )
    incident, outgoing = scene.incident_partition(), scene.receiver_partition()
    tile = build_tile(scene.heightfield())
    tracer = Tracer(tile)
    cells = range(incident.n)
    streams = np.random.SeedSequence(scene.simulation["seed"]).spawn(incident.n)

    def rng(i):
        return np.random.default_rng(streams[i])

    rays = [primary_rays(tile, incident, i, args.rays, rng(i)) for i in cells]
    rays = [(o.astype(np.float32), d.astype(np.float32)) for o, d in rays]

    def raw(ray_sets=rays):
        with ThreadPoolExecutor(threads) as pool:
            list(pool.map(lambda od: tracer.scene.run(*od), ray_sets))

    # The same rays in random order: what the spatial ordering of origins buys Embree.
    order = [np.random.default_rng(i).permutation(args.rays) for i in cells]
    shuffled = [(o[p], d[p]) for (o, d), p in zip(rays, order, strict=True)]

    def tracing():
        with ThreadPoolExecutor(threads) as pool:
            return list(
                pool.map(lambda i: trace_cell(tracer, incident, outgoing, i, args.rays, args.bounces, rng(i)), cells)
            )

    n_primary = incident.n * args.rays
    (t_raw, t_shuffled, t_trace, t_sim), (_, _, results, table) = interleaved_best(
        args.repeat, raw, lambda: raw(shuffled), tracing, lambda: gonio.simulate(scene)
    )
    segments = int(table.stats["segments"].sum())
    assert segments == sum(r.segments for r in results)
    raw_rate = n_primary / t_raw

    print(f"machine: {os.cpu_count()} cores; threads: {threads}")
    print(f"mesh: {len(tile.mesh.faces):,} triangles ({args.resolution}^2 heightfield); max_bounces: {args.bounces}")
    print(
        f"primary rays: {n_primary:,} ({incident.n} cells x {args.rays:,}); segments: {segments:,} "
        f"({segments / n_primary:.2f} per primary ray)"
    )
    print(f"raw embreex : {raw_rate / 1e6:7.3f} M rays/s     ({t_raw:.3f} s)")
    print(f"  (same rays shuffled: {n_primary / t_shuffled / 1e6:.3f} M rays/s; not the baseline)")
    for name, t in (("tracing", t_trace), ("end to end", t_sim)):
        print(
            f"{name:<12}: {segments / t / 1e6:7.3f} M segments/s ({t:.3f} s, {n_primary / t / 1e6:.3f} M primary "
            f"rays/s)  ratio {segments / t / raw_rate:.3f}"
        )


if __name__ == "__main__":
    main()
