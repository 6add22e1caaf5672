"""This checkout against an earlier commit on one scene: end-to-end time, each in fresh processes, in turn.

The scene: a 256^2 height file (a Gaussian surface, alpha 0.4, 8 samples per
correlation length, written once), 3 x 3 incident and 16 x 16 outgoing
Shirley-Chiu cells, 500k rays per cell, single scattering, every core. Each
side runs ``--pairs`` times, alternating, in a process of its own (imports
and numba's cache loaded, one warm-up run, then the best of 3 runs of
``gonio.simulate``), so that drift in the machine's speed falls on both. The
earlier commit is checked out into a temporary git worktree and imported from
there. In the same process as this checkout's runs, raw embreex traces the
scene's primary rays on the same mesh: segments per second over raw embreex
rays per second is the ratio bench.py reports.

    python scripts/bench_against.py [--commit eb6c222] [--pairs 9] [--rays 500000]

Prints a table of the pairs and their median ratio; writes outputs/bench_against.json.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

SCENE = """\
[surface]
generator = "file"
path = "{path}"
[incident]
scheme = "shirley-chiu"
resolution = 3
[receiver]
scheme = "shirley-chiu"
resolution = 16
[simulation]
rays_per_cell = {rays}
max_bounces = 1
"""

CHILD = """
import json, sys, time
import numpy as np
import gonio
scene = gonio.Scene.from_toml(sys.argv[1])
gonio.simulate(scene)
best = float("inf")
for _ in range(3):
    t0 = time.perf_counter()
    table = gonio.simulate(scene)
    best = min(best, time.perf_counter() - t0)
out = {"seconds": best, "segments": int(table.stats["segments"].sum()), "rays": int(table.stats["rays"].sum())}
if sys.argv[2] == "raw":
    from concurrent.futures import ThreadPoolExecutor
    from embreex import rtcore_scene
    from embreex.mesh_construction import TriangleMesh
    from gonio.mesh import build_tile
    from gonio.rays import primary_rays
    from gonio.threads import resolve_threads
    tile = build_tile(scene.heightfield())
    raw = rtcore_scene.EmbreeScene(robust=True)
    TriangleMesh(raw, np.ascontiguousarray(tile.mesh.vertices, np.float32), tile.mesh.faces.astype(np.int32))
    incident, n = scene.incident_partition(), scene.simulation["rays_per_cell"]
    streams = np.random.SeedSequence(0).spawn(incident.n)
    rays = [primary_rays(tile, incident, i, n, np.random.default_rng(streams[i])) for i in range(incident.n)]
    rays = [(o.astype(np.float32), d.astype(np.float32)) for o, d in rays]
    raw.run(*(a[:1000] for a in rays[0]))
    with ThreadPoolExecutor(resolve_threads(0)) as pool:
        t_raw = float("inf")
        for _ in range(3):
            t0 = time.perf_counter()
            list(pool.map(lambda od: raw.run(*od), rays))
            t_raw = min(t_raw, time.perf_counter() - t0)
    out["raw_rays_per_s"] = incident.n * n / t_raw
print(json.dumps(out))
"""


def child(python_path: Path, scene: Path, raw: bool) -> dict:
    env = dict(os.environ, PYTHONPATH=str(python_path))
    cmd = [sys.executable, "-c", CHILD, str(scene), "raw" if raw else "-"]
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True, cwd=python_path)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--commit", default="eb6c222", help="the earlier commit (default: before the surface-error tallies)"
    )
    ap.add_argument("--pairs", type=int, default=9)
    ap.add_argument("--rays", type=int, default=500_000, help="rays per incident cell")
    args = ap.parse_args()
    import gonio

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        hf = gonio.Heightfield.gaussian(resolution=256, correlation_length=8 / 256, alpha=0.4, seed=3)
        import numpy as np

        np.save(tmp / "surface.npy", hf.height)
        scene = tmp / "scene.toml"
        scene.write_text(SCENE.format(path=tmp / "surface.npy", rays=args.rays))
        ref = tmp / "ref"
        subprocess.run(
            ["git", "-C", str(ROOT), "worktree", "add", "--detach", str(ref), args.commit],
            check=True,
            capture_output=True,
        )
        try:
            rows = []
            for k in range(args.pairs):
                order = [("today", ROOT), ("ref", ref)] if k % 2 == 0 else [("ref", ref), ("today", ROOT)]
                row = {name: child(path, scene, raw=name == "today") for name, path in order}
                row["ratio"] = row["today"]["seconds"] / row["ref"]["seconds"]
                rows.append(row)
                t, r = row["today"], row["ref"]
                print(
                    f"pair {k + 1}: today {t['seconds']:.3f} s, {args.commit} {r['seconds']:.3f} s, "
                    f"ratio {row['ratio']:.3f}; today's segments/s over raw embreex rays/s "
                    f"{t['segments'] / t['seconds'] / t['raw_rays_per_s']:.2f}",
                    flush=True,
                )
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(ref)], check=False)
    ratios = [r["ratio"] for r in rows]
    to_raw = [r["today"]["segments"] / r["today"]["seconds"] / r["today"]["raw_rays_per_s"] for r in rows]
    summary = {
        "commit": args.commit,
        "pairs": rows,
        "median_ratio": statistics.median(ratios),
        "slower_in": sum(x > 1 for x in ratios),
        "median_ratio_to_raw_embreex": statistics.median(to_raw),
        "median_raw_embreex_rays_per_s": statistics.median(r["today"]["raw_rays_per_s"] for r in rows),
    }
    print(
        f"median time ratio today / {args.commit}: {summary['median_ratio']:.3f} "
        f"(today slower in {summary['slower_in']} of {len(rows)} pairs); "
        f"median segments/s over raw embreex rays/s: {summary['median_ratio_to_raw_embreex']:.2f} "
        f"(raw embreex {summary['median_raw_embreex_rays_per_s'] / 1e6:.2f} M rays/s)"
    )
    out = ROOT / "outputs"
    out.mkdir(exist_ok=True)
    (out / "bench_against.json").write_text(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
