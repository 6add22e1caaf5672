"""gonio against Radiance's genBSDF on the same surfaces: agreement, energy at grazing, wall time at equal rays.

genBSDF (here pyradiance's ``generate_bsdf``, which drives Radiance's
``rfluxmtx`` as the genBSDF script does) traces the surface as a mesh of
mirror facets (``metal``, specularity 1, roughness 0), tiled 3 x 3, with
rays sent from the central tile only (``dim``), up to 8 reflections
(``-lr 8``); its Klems-full matrix is wrapped as WINDOW XML and read back
with ``BRDFTable.from_klems_xml``. gonio traces the same heightfield
(periodic, Klems cells on both sides, ``max_bounces = 8``, mirror facets).
Both tools send the same number of rays from each incident Klems cell and
run on the same cores.

A WINDOW file's front is the exterior, Radiance's -z side: the mesh given
to genBSDF is gonio's mirrored through z = 0 (``z -> -z``), behind the
plane, facing the exterior, which is the surface gonio traces seen through
that mirror; its front reflection is then gonio's table
(:mod:`gonio.klems_xml`). Brushed grooves, whose table changes when turned,
check that every convention matches.

Agreement is the relative L2 difference over incident cells up to 60 deg
(``gonio.compare`` with the XML as the other table), set beside the noise
both tables carry: gonio's Monte Carlo error, and genBSDF's. Radiance's
sampling is seeded the same in every run, so genBSDF's noise comes from
its runs at two ray counts N < M: their difference has variance
``s_N^2 (1 + N / M)`` for Monte Carlo noise ``s_N`` falling as 1 / sqrt(N).
Energy at grazing: the
albedo of the 82.5 deg ring (mirror facets lose none; what is missing left
sideways or was cut by the reflection limit).

    python scripts/vs_genbsdf.py [--rays 2000,20000] [--resolution 128]

Writes outputs/studies/vs_genbsdf.md and .csv.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
from _study import publish
from pyradiance import __file__ as pyradiance_init
from pyradiance.genbsdf import SamplingBox, generate_bsdf, generate_xml

import gonio
from gonio import compare as cmp
from gonio.mesh import build_tile

SURFACES = {
    "gaussian alpha 0.3": {"generator": "gaussian", "correlation_length": 1 / 16, "alpha": 0.3, "seed": 1},
    "brushed grooves": {"generator": "brushed", "alpha": 0.3, "seed": 1},
}
BOUNCES = 8


def genbsdf_device(surface: dict, resolution: int, work: Path) -> tuple[Path, SamplingBox]:
    """The surface as genBSDF's device: gonio's mesh tiled 3 x 3, mirrored behind z = 0; and the central tile."""
    scene = gonio.Scene.from_dict({"surface": surface | {"resolution": resolution}})
    tile = build_tile(scene.heightfield())
    v, f = np.asarray(tile.mesh.vertices), np.asarray(tile.mesh.faces)
    px, py = tile.period
    shifts = [np.array([i * px, j * py, 0.0]) for i in range(3) for j in range(3)]
    vertices = np.concatenate([v + shift for shift in shifts]) * [1, 1, -1]
    vertices[:, 2] -= vertices[:, 2].max() + 1e-9
    faces = np.concatenate([f + k * len(v) for k in range(9)])[:, ::-1]  # mirrored: keep the normals outward
    with open(work / "surface.obj", "w") as obj:
        np.savetxt(obj, vertices, fmt="v %.9g %.9g %.9g")
        np.savetxt(obj, faces + 1, fmt="f %d %d %d")
    obj2mesh = Path(pyradiance_init).parent / "bin" / "obj2mesh"
    subprocess.run([str(obj2mesh), str(work / "surface.obj"), str(work / "surface.rtm")], check=True)
    device = work / "device.rad"
    device.write_text(f"void metal facet\n0\n0\n5 1 1 1 1 0\n\nfacet mesh surface\n1 {work / 'surface.rtm'}\n0\n0\n")
    box = SamplingBox(px, 2 * px, py, 2 * py, float(vertices[:, 2].min()), float(vertices[:, 2].max()))
    return device, box


def run_genbsdf(device: Path, box: SamplingBox, rays: int, work: Path) -> tuple[gonio.BRDFTable, float]:
    began = time.perf_counter()
    result = generate_bsdf(
        str(device),
        nsamp=rays,
        basis="kf",
        dim=box,
        nproc=os.cpu_count() or 1,
        params=["-lr", str(BOUNCES), "-ab", "0"],
    )
    seconds = time.perf_counter() - began
    xml = work / f"genbsdf_{rays}.xml"
    xml.write_bytes(generate_xml(vis_results=result, basis="kf"))
    return gonio.BRDFTable.from_klems_xml(xml), seconds


def run_gonio(surface: dict, resolution: int, rays: int) -> tuple[gonio.BRDFTable, float]:
    scene = gonio.Scene.from_dict(
        {
            "surface": surface | {"resolution": resolution},
            "incident": {"scheme": "klems"},
            "receiver": {"scheme": "klems"},
            "simulation": {"rays_per_cell": rays, "max_bounces": BOUNCES},
        }
    )
    began = time.perf_counter()
    table = gonio.simulate(scene)
    return table, time.perf_counter() - began


def relative_l2(table: gonio.BRDFTable, values: np.ndarray) -> float:
    return cmp.compare(table, "other", values=values, theta_max=np.radians(60)).overall["relative_l2"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rays", default="2000,20000", help="rays per incident Klems cell, comma-separated")
    parser.add_argument("--resolution", type=int, default=128, help="samples per side of the surface")
    args = parser.parse_args()
    rows = []
    for name, surface in SURFACES.items():
        with tempfile.TemporaryDirectory(prefix="vs_genbsdf") as tmp:
            work = Path(tmp)
            device, box = genbsdf_device(surface, args.resolution, work)
            counts = sorted(int(r) for r in args.rays.split(","))
            runs = {rays: run_genbsdf(device, box, rays, work) for rays in counts}
            for rays in counts:
                table, t_gonio = run_gonio(surface, args.resolution, rays)
                first, t_genbsdf = runs[rays]
                grazing = table.incident.theta_center > np.radians(80)
                c = cmp.compare(table, "genBSDF", values=first.brdf[..., 0], theta_max=np.radians(60))
                rows.append(
                    {
                        "surface": name,
                        "rays_per_cell": rays,
                        "relative_l2": round(c.overall["relative_l2"], 4),
                        "gonio_noise_l2": round(c.overall["noise_l2"], 4),
                        "genbsdf_noise_l2": round(_noise(table, runs, rays), 4),
                        "both_noise_l2": round(float(np.hypot(c.overall["noise_l2"], _noise(table, runs, rays))), 4),
                        "albedo_82_gonio": round(float(table.albedo()[grazing, 0].mean()), 4),
                        "albedo_82_genbsdf": round(float(first.albedo()[grazing, 0].mean()), 4),
                        "seconds_gonio": round(t_gonio, 2),
                        "seconds_genbsdf": round(t_genbsdf, 2),
                        "speed_ratio": round(t_genbsdf / t_gonio, 1),
                    }
                )
                print(rows[-1], flush=True)
    summary = [
        "# gonio against genBSDF",
        "",
        f"Same surfaces ({args.resolution}^2 samples, mirror facets, up to {BOUNCES} reflections), Klems full",
        "cells both sides, equal rays per incident cell, the same cores. genBSDF's table read back from its",
        "XML by gonio (front reflection; its mesh mirrored behind z = 0). Relative L2 over theta_i <= 60 deg.",
        "",
        "| surface | rays/cell | rel. L2 | gonio noise | genBSDF noise | noise of both | albedo 82.5 gonio / genBSDF "
        "| gonio s | genBSDF s | genBSDF / gonio time |",
        "|---|---|---|---|---|---|---|---|---|---|",
        *(
            f"| {r['surface']} | {r['rays_per_cell']:,} | {r['relative_l2']} | {r['gonio_noise_l2']} | "
            f"{r['genbsdf_noise_l2']} | {r['both_noise_l2']} | {r['albedo_82_gonio']} / {r['albedo_82_genbsdf']} | "
            f"{r['seconds_gonio']} | {r['seconds_genbsdf']} | {r['speed_ratio']} |"
            for r in rows
        ),
        "",
        "Agreement within the noise of both tables, sqrt(gonio^2 + genBSDF^2), means the two tools compute the",
        "same BRDF. genBSDF's noise: from its runs at the fewest and the most rays (module docstring).",
    ]
    publish("vs_genbsdf", rows, summary)


def _noise(table: gonio.BRDFTable, runs: dict, rays: int) -> float:
    """genBSDF's relative L2 noise at ``rays`` (relative to ``table``'s lobe), from its runs at the fewest rays
    and the most: nan with one ray count."""
    low, high = min(runs), max(runs)
    if low == high:
        return float("nan")
    difference = runs[low][0].brdf[..., 0] - runs[high][0].brdf[..., 0]
    at_low = relative_l2(table, table.brdf[..., 0] + difference) / np.sqrt(1 + low / high)
    return at_low * np.sqrt(low / rays)


if __name__ == "__main__":
    main()
