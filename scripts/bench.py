"""Pipeline throughput against raw Embree on the same mesh, how the cost grows, and memory per triangle; one run.

1. Throughput, single and multiple scattering, same thread count, same mesh
   (a Gaussian surface, alpha 0.4) and the same primary rays (the streams
   gonio.simulate uses):

     raw embreex   : embreex's ``EmbreeScene.run`` on every incident cell's
                     primary rays (facet index only, the cheapest full
                     query; one ``rtcIntersect1`` per ray), no gonio code;
     raw Embree    : the same rays through ``rtcIntersect8``, 8 rays a
                     query, in a compiled loop (gonio.embree.first_hits) on
                     gonio's Embree scene, no gonio code: the same library,
                     the same triangles given to Embree as quads (one per
                     grid cell), without embreex's per-call conversions;
     tracing       : gonio's per-cell worker (sampling, wrap tracing,
                     reflection, binning) on an Embree scene built beforehand;
     end to end    : gonio.simulate, which also builds the heightfield and
                     the mesh and the Embree scene.

   Throughput is segments per second: every query sent to Embree (primary,
   wrapped and reflected rays). The ratio is pipeline segments/s over raw
   embreex rays/s (and, stricter, over raw Embree rays/s); "cores busy" is
   process CPU time over wall time. The same ratio per CPU-second (segments
   per CPU-second over raw rays per CPU-second) does not count time the
   process was not running: on a shared host, whose other guests take CPU
   time from this one (steal), it is the steadier reading; the wall-time
   ratio is the one a user waits for.
2. Time against the number of rays per cell, on the same mesh.
3. Time and peak memory against the number of triangles, each size in a
   fresh process: peak RSS once the surface, mesh and Embree scene are built,
   less that of a 16 x 16 surface, per triangle; and the peak of the whole run
   (which adds the rays in flight, about 0.5 GB per thread). The embreex
   scene of the raw column is built after that reading, and timed apart.
   Raw and tracing rates are, as in section 1, the best of ``--repeat``
   turns taken in turn, after a first small call of each.

4. With ``--against COMMIT``: this checkout against an earlier commit on one
   scene, in fresh processes taken in turn (``scripts/bench_against.py``),
   and this checkout's segments/s over raw embreex rays/s in the same runs.
5. With ``--honest``: what an honest error costs (``scripts/honest_cost.py``):
   seconds and raw-embreex-ray equivalents for a full 64 x 1024 table within
   5%, 2% and 1% of Beckmann-Smith, pooled and not.

    python scripts/bench.py [--resolution 512] [--incident 8] [--rays 100000] [--threads 0]
                            [--sizes 128,256,512,1024,2048] [--ray-counts 10000,30000,100000,300000]
                            [--against eb6c222] [--honest]

Writes outputs/bench.md (the tables) and outputs/bench.json.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import trimesh  # noqa: F401  (gonio.mesh imports it on first use: loaded here, so that no build time includes it)
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh

import gonio
from gonio.mesh import build_tile
from gonio.plan import proc_bytes
from gonio.rays import primary_rays
from gonio.run import reuse_freed_memory
from gonio.simulate import trace_cell
from gonio.threads import resolve_threads
from gonio.tracer import Tracer

OUT = Path(__file__).resolve().parent.parent / "outputs"


def interleaved_best(repeat, *fns):
    """Shortest wall time (and CPU time of that round) of each function over ``repeat`` rounds, run in turn.

    Interleaving keeps drift in the machine's speed out of the ratios.
    """
    best, cpu, out = [float("inf")] * len(fns), [0.0] * len(fns), [None] * len(fns)
    for _ in range(repeat):
        for k, fn in enumerate(fns):
            c0, t0 = time.process_time(), time.perf_counter()
            out[k] = fn()
            wall = time.perf_counter() - t0
            if wall < best[k]:
                best[k], cpu[k] = wall, time.process_time() - c0
    return best, cpu, out


def scene_for(resolution: int, incident: int, rays: int, bounces: int, threads: int) -> gonio.Scene:
    return gonio.Scene.from_dict(
        {
            "surface": {
                "generator": "gaussian",
                "resolution": resolution,
                "correlation_length": 8 / resolution,
                "alpha": 0.4,
            },
            "incident": {"scheme": "shirley-chiu", "resolution": incident},
            "receiver": {"scheme": "shirley-chiu", "resolution": 32},
            "simulation": {"rays_per_cell": rays, "max_bounces": bounces, "threads": threads},
        }
    )


def throughput(args, threads: int, bounces: int) -> dict:
    """Section 1 for one max_bounces: raw, tracing and end-to-end rates on one mesh.

    The cells go in groups of 4 per thread; raw embreex, raw Embree and
    tracing take turns on each group, and each keeps its best time per group:
    the machine's speed drifts over seconds, not within one group's turn.
    """
    scene = scene_for(args.resolution, args.incident, args.rays, bounces, threads)
    incident, outgoing = scene.incident_partition(), scene.receiver_partition()
    tile = build_tile(scene.heightfield())
    tracer, embreex_scene = Tracer(tile), embreex_scene_of(tile)
    streams = np.random.SeedSequence(scene.simulation["seed"]).spawn(incident.n)
    rays = [primary_rays(tile, incident, i, args.rays, np.random.default_rng(streams[i])) for i in range(incident.n)]
    rays32 = [(o.astype(np.float32), d.astype(np.float32)) for o, d in rays]  # as embreex takes them

    with ThreadPoolExecutor(threads) as pool:

        def raw(group):
            list(pool.map(lambda i: embreex_scene.run(*rays32[i]), group))

        def raw_embree(group):
            list(pool.map(lambda i: tracer.intersect(*rays[i]), group))

        def tracing(group):
            return list(
                pool.map(lambda i: trace_cell(tracer, incident, outgoing, i, args.rays, bounces, streams[i]), group)
            )

        t_raw = t_embree = t_trace = c_raw = c_embree = c_trace = 0.0
        results = []
        for first in range(0, incident.n, 4 * threads):
            group = range(first, min(first + 4 * threads, incident.n))
            (a, b, c), (ca, cb, cc), (_, _, out) = interleaved_best(
                args.repeat, *(lambda f=f, g=group: f(g) for f in (raw, raw_embree, tracing))
            )
            t_raw, t_embree, t_trace = t_raw + a, t_embree + b, t_trace + c
            c_raw, c_embree, c_trace = c_raw + ca, c_embree + cb, c_trace + cc
            results += out
        # End to end is one whole run; it takes turns with a whole raw pass, against which it is compared.
        (t_raw_all, t_sim), (c_raw_all, c_sim), (_, table) = interleaved_best(
            args.repeat, lambda: raw(range(incident.n)), lambda: gonio.simulate(scene)
        )
    n_primary = incident.n * args.rays
    segments = int(table.stats["segments"].sum())
    assert segments == sum(r.segments for r in results)  # the same work, whichever way it ran
    raw_rate, embree_rate = n_primary / t_raw, n_primary / t_embree
    row = {"bounces": bounces, "triangles": len(tile.mesh.faces), "primary": n_primary, "segments": segments}
    row["raw"] = {"rays_per_s": raw_rate, "seconds": t_raw, "cores_busy": c_raw / t_raw}
    row["raw_embree"] = {"rays_per_s": embree_rate, "seconds": t_embree, "cores_busy": c_embree / t_embree}
    for name, t, c, t_ref, c_ref in (
        ("tracing", t_trace, c_trace, t_raw, c_raw),
        ("end_to_end", t_sim, c_sim, t_raw_all, c_raw_all),
    ):
        row[name] = {
            "segments_per_s": segments / t,
            "primary_per_s": n_primary / t,
            "seconds": t,
            "ratio": segments / t / (n_primary / t_ref),
            "ratio_embree": segments / t / embree_rate,
            "cpu_ratio": (segments / c) / (n_primary / c_ref),
            "cores_busy": c / t,
        }
    return row


def embreex_scene_of(tile) -> rtcore_scene.EmbreeScene:
    """The tile's mesh in an embreex scene (robust, as gonio's), committed by a first query."""
    scene = rtcore_scene.EmbreeScene(robust=True)
    TriangleMesh(scene, np.ascontiguousarray(tile.mesh.vertices, np.float32), tile.mesh.faces.astype(np.int32))
    scene.run(np.zeros((1, 3), np.float32), np.array([[0, 0, -1]], np.float32))
    return scene


def versus_rays(args, threads: int) -> list[dict]:
    """Section 2: end-to-end time of gonio.simulate against rays per cell (mesh built each time)."""
    rows = []
    for rays in args.ray_counts:
        scene = scene_for(args.resolution, args.incident, rays, 1, threads)
        (t,), _, (table,) = interleaved_best(args.repeat, lambda s=scene: gonio.simulate(s))
        n = int(table.stats["rays"].sum())
        rows.append({"rays_per_cell": rays, "primary": n, "seconds": t, "primary_per_s": n / t})
    return rows


def one_size(resolution: int, threads: int, rays: int, repeat: int) -> dict:
    """Section 3 for one mesh, in this (fresh) process: build times, peak memory, raw and tracing rates.

    The rates are the best of ``repeat`` turns, raw and tracing in turn.
    """
    scene = scene_for(resolution, 4, rays, 1, threads)
    t0 = time.perf_counter()
    hf = scene.heightfield()
    t1 = time.perf_counter()
    tile = build_tile(hf)
    t2 = time.perf_counter()
    tracer = Tracer(tile)
    t3 = time.perf_counter()
    built = peak_rss()  # surface, mesh and Embree scene, before any ray
    t_x = time.perf_counter()
    embreex_scene = embreex_scene_of(tile)  # for the raw column (its build: embreex copies the mesh element-wise)
    embreex_build = time.perf_counter() - t_x
    incident, outgoing = scene.incident_partition(), scene.receiver_partition()
    streams = np.random.SeedSequence(1).spawn(incident.n)
    cells = range(incident.n)
    rays_od = [primary_rays(tile, incident, i, rays, np.random.default_rng(streams[i])) for i in cells]
    rays_od = [(o.astype(np.float32), d.astype(np.float32)) for o, d in rays_od]
    with ThreadPoolExecutor(threads) as pool:
        # First calls load the compiled loops from numba's cache: outside the timings, as in section 1.
        trace_cell(tracer, incident, outgoing, 0, 1000, 1, streams[0])
        embreex_scene.run(*(a[:1000] for a in rays_od[0]))
        (t_raw, t_trace), _, (_, results) = interleaved_best(
            repeat,
            lambda: list(pool.map(lambda od: embreex_scene.run(*od), rays_od)),
            lambda: list(pool.map(lambda i: trace_cell(tracer, incident, outgoing, i, rays, 1, streams[i]), cells)),
        )
    segments = sum(r.segments for r in results)
    n = incident.n * rays
    return {
        "resolution": resolution,
        "triangles": len(tile.mesh.faces),
        "heightfield_s": t1 - t0,
        "mesh_s": t2 - t1,
        "embree_build_s": t3 - t2,
        "embreex_build_s": embreex_build,
        "raw_rays_per_s": n / t_raw,
        "tracing_segments_per_s": segments / t_trace,
        "ratio": segments / t_trace / (n / t_raw),
        "built_rss_bytes": built,
        "peak_rss_bytes": peak_rss(),
    }


def cpu_ticks() -> tuple[int, int] | None:
    """(all, steal) CPU ticks of this machine so far, from /proc/stat; None where there is none."""
    try:
        fields = [int(v) for v in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    except (OSError, ValueError):
        return None
    return sum(fields), fields[7] if len(fields) > 7 else 0


def peak_rss() -> int:
    """Peak resident memory of this process so far, in bytes.

    VmHWM belongs to this program's memory map; getrusage's ru_maxrss would
    carry the parent's peak over exec and hide small sizes.
    """
    peak = proc_bytes("/proc/self/status", "VmHWM")
    if peak is not None:
        return peak
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def versus_triangles(args, threads: int) -> list[dict]:
    """Section 3: each size in a child process, so that its peak memory is its own."""
    rows = []
    for size in [16, *args.sizes]:
        cmd = [sys.executable, __file__, "--one-size", str(size), "--threads", str(threads), "--rays", str(args.rays)]
        cmd += ["--repeat", str(args.repeat)]
        done = subprocess.run(cmd, capture_output=True, text=True, check=True)
        rows.append(json.loads(done.stdout))
    base = rows.pop(0)["built_rss_bytes"]  # the interpreter, numpy and Embree themselves
    for row in rows:
        row["bytes_per_triangle"] = (row["built_rss_bytes"] - base) / row["triangles"]
    return rows


def markdown(report: dict) -> str:
    cores, threads = report["cores"], report["threads"]
    steal = report.get("steal")
    host = f"; the host took {steal:.0%} of this machine's CPU time during the run (steal)" if steal is not None else ""
    out = [f"# gonio benchmark\n\nmachine: {cores} cores; threads: {threads}; numbers from one run{host}.\n"]
    out.append("## Throughput against raw embreex (same mesh, same rays, same threads)\n")
    out.append(
        "| max_bounces | triangles | segments / primary | raw embreex M rays/s | raw Embree M rays/s "
        "| tracing M seg/s | ratio (to raw Embree) | per CPU-second | end to end M seg/s | ratio (to raw Embree) "
        "| per CPU-second | M primary rays/s (end to end) | cores busy (raw / tracing / e2e) |"
    )
    out.append("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in report["throughput"]:
        tr, e2e, raw = r["tracing"], r["end_to_end"], r["raw"]
        out.append(
            f"| {r['bounces']} | {r['triangles']:,} | {r['segments'] / r['primary']:.2f} "
            f"| {raw['rays_per_s'] / 1e6:.3f} | {r['raw_embree']['rays_per_s'] / 1e6:.3f} "
            f"| {tr['segments_per_s'] / 1e6:.3f} | {tr['ratio']:.2f} ({tr['ratio_embree']:.2f}) "
            f"| {tr['cpu_ratio']:.2f} | {e2e['segments_per_s'] / 1e6:.3f} "
            f"| {e2e['ratio']:.2f} ({e2e['ratio_embree']:.2f}) | {e2e['cpu_ratio']:.2f} "
            f"| {e2e['primary_per_s'] / 1e6:.3f} "
            f"| {raw['cores_busy']:.2f} / {tr['cores_busy']:.2f} / {e2e['cores_busy']:.2f} |"
        )
    out.append("\n## End-to-end time against rays per cell\n")
    out.append("| rays per cell | primary rays | seconds | M primary rays/s |")
    out.append("|---|---|---|---|")
    for r in report["versus_rays"]:
        out.append(
            f"| {r['rays_per_cell']:,} | {r['primary']:,} | {r['seconds']:.2f} | {r['primary_per_s'] / 1e6:.3f} |"
        )
    fit = report["rays_fit"]
    out.append(f"\nLeast squares: seconds = {fit['fixed_s']:.3f} + {fit['us_per_ray']:.3f} us x primary rays.\n")
    out.append("## Time and memory against triangles\n")
    out.append(
        "| heightfield | triangles | heightfield s | mesh s | Embree build s (embreex's) | raw embreex M rays/s "
        "| tracing M seg/s | ratio | MiB built | MiB at peak | bytes / triangle |"
    )
    out.append("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in report["versus_triangles"]:
        out.append(
            f"| {r['resolution']}^2 | {r['triangles']:,} | {r['heightfield_s']:.2f} | {r['mesh_s']:.2f} "
            f"| {r['embree_build_s']:.2f} ({r['embreex_build_s']:.2f}) | {r['raw_rays_per_s'] / 1e6:.3f} "
            f"| {r['tracing_segments_per_s'] / 1e6:.3f} | {r['ratio']:.2f} | {r['built_rss_bytes'] / 2**20:,.0f} "
            f"| {r['peak_rss_bytes'] / 2**20:,.0f} | {r['bytes_per_triangle']:.0f} |"
        )
    return "\n".join(out) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolution", type=int, default=512, help="heightfield samples per side (sections 1, 2)")
    ap.add_argument("--incident", type=int, default=8, help="shirley-chiu N of the incident side")
    ap.add_argument("--rays", type=int, default=100_000, help="rays per incident cell")
    ap.add_argument("--threads", type=int, default=0, help="0 = all cores")
    ap.add_argument("--bounces", type=int, default=8, help="max_bounces of the multiple-scattering row")
    ap.add_argument("--repeat", type=int, default=3, help="best of this many timings")
    ap.add_argument("--sizes", default="128,256,512,1024,2048", help="heightfield sides for section 3")
    ap.add_argument("--ray-counts", default="10000,30000,100000,300000", help="rays per cell for section 2")
    ap.add_argument("--against", help="an earlier commit to time this checkout against (section 4)")
    ap.add_argument("--honest", action="store_true", help="add what an honest error costs (section 5)")
    ap.add_argument("--one-size", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args()
    threads = resolve_threads(args.threads)
    reuse_freed_memory()  # as a run does
    if args.one_size:
        print(json.dumps(one_size(args.one_size, threads, args.rays, args.repeat)))
        return
    args.sizes = [int(s) for s in args.sizes.split(",")]
    args.ray_counts = [int(s) for s in args.ray_counts.split(",")]
    report = {"cores": os.cpu_count(), "threads": threads}
    before = cpu_ticks()
    report["throughput"] = [throughput(args, threads, b) for b in (1, args.bounces)]
    report["versus_rays"] = rows = versus_rays(args, threads)
    slope, fixed = np.polyfit([r["primary"] for r in rows], [r["seconds"] for r in rows], 1)
    report["rays_fit"] = {"fixed_s": float(fixed), "us_per_ray": float(slope * 1e6)}
    report["versus_triangles"] = versus_triangles(args, threads)
    after = cpu_ticks()
    if before and after:
        report["steal"] = (after[1] - before[1]) / max(after[0] - before[0], 1)
    text = markdown(report)
    for wanted, script, extra, title in (
        (args.against, "bench_against.py", ["--commit", str(args.against)], f"Against {args.against}"),
        (args.honest, "honest_cost.py", [], "What an honest error costs"),
    ):
        if wanted:
            path = Path(__file__).with_name(script)
            done = subprocess.run([sys.executable, str(path), *extra], capture_output=True, text=True)
            text += f"\n## {title}\n\n" + (done.stdout or done.stderr).strip() + "\n"
    print(text)
    OUT.mkdir(exist_ok=True)
    (OUT / "bench.md").write_text(text)
    (OUT / "bench.json").write_text(json.dumps(report, indent=2))
    print(f"wrote {OUT / 'bench.md'} and {OUT / 'bench.json'}")


if __name__ == "__main__":
    main()
