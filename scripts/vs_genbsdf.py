"""gonio against Radiance's genBSDF on the same surfaces: agreement, energy at grazing, wall time at equal rays.

genBSDF (here pyradiance's ``generate_bsdf``, which drives Radiance's
``rfluxmtx`` as the genBSDF script does) traces the surface as a mesh of
mirror facets (``metal``, specularity 1, roughness 0), tiled 3 x 3, with
rays sent from the central tile only (``dim``), up to 8 reflections
(``-lr 8``); its Klems-full matrix is wrapped as WINDOW XML (``wrapBSDF``)
and read back with ``gonio.foreign.from_klems_xml``. gonio traces the same
heightfield (periodic, Klems cells on both sides, ``max_bounces = 8``,
mirror facets) and writes its own XML (``gonio export --format klems``).
Both tools send the same number of rays from each incident Klems cell and
run on the same cores.

The surface is placed as genBSDF's manual asks: the positive z axis points
into the room and the geometry lies below z = 0, facing +z, as gonio's own
heightfield is (shifted down, not mirrored). genBSDF samples the room side
alone (its "back", the block WINDOW calls ``Reflection Back``), which
Radiance's library reads as its front, the side a floor's normal points to;
gonio writes its table as that same block (:mod:`gonio.klems_xml`).
Brushed grooves, whose table changes when turned or mirrored, check that
every convention matches.

Both XML files are then drawn the way Radiance users meet them: an
up-facing floor of material ``BSDF``, lit by a small sun and seen by
``rtrace`` from the room (:func:`gonio.renderers.rtrace_floor`, without
the jitter of cells, so that each value is one pair of cells), at several
sun and view directions. Each render's noise is that of the pair of cells
it shows: gonio's Monte Carlo error, and genBSDF's from its two runs.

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

Writes outputs/studies/vs_genbsdf.md and .csv (and vs_genbsdf_floor.csv, the renders).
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
from pyradiance.genbsdf import SamplingBox, generate_bsdf
from pyradiance.util import WrapBSDF

import gonio
from gonio import compare as cmp
from gonio.mesh import build_tile
from gonio.renderers import rtrace_floor

SURFACES = {
    "gaussian alpha 0.3": {"generator": "gaussian", "correlation_length": 1 / 16, "alpha": 0.3, "seed": 1},
    "brushed grooves": {"generator": "brushed", "alpha": 0.3, "seed": 1},
}
BOUNCES = 8


def genbsdf_device(surface: dict, resolution: int, work: Path) -> tuple[Path, SamplingBox]:
    """The surface as genBSDF's device: gonio's mesh tiled 3 x 3, facing +z below z = 0; and the central tile."""
    scene = gonio.Scene.from_dict({"surface": surface | {"resolution": resolution}})
    tile = build_tile(scene.heightfield())
    v, f = np.asarray(tile.mesh.vertices), np.asarray(tile.mesh.faces)
    px, py = tile.period
    shifts = [np.array([i * px, j * py, 0.0]) for i in range(3) for j in range(3)]
    vertices = np.concatenate([v + shift for shift in shifts])
    vertices[:, 2] -= vertices[:, 2].max() + 1e-9  # below z = 0, the room above it
    faces = np.concatenate([f + k * len(v) for k in range(9)])  # normals up, into the room, as gonio's
    with open(work / "surface.obj", "w") as obj:
        np.savetxt(obj, vertices, fmt="v %.9g %.9g %.9g")
        np.savetxt(obj, faces + 1, fmt="f %d %d %d")
    obj2mesh = Path(pyradiance_init).parent / "bin" / "obj2mesh"
    subprocess.run([str(obj2mesh), str(work / "surface.obj"), str(work / "surface.rtm")], check=True)
    device = work / "device.rad"
    device.write_text(f"void metal facet\n0\n0\n5 1 1 1 1 0\n\nfacet mesh surface\n1 {work / 'surface.rtm'}\n0\n0\n")
    box = SamplingBox(px, 2 * px, py, 2 * py, float(vertices[:, 2].min()), float(vertices[:, 2].max()))
    return device, box


def run_genbsdf(device: Path, box: SamplingBox, rays: int, work: Path) -> tuple[gonio.BRDFTable, Path, float]:
    """genBSDF's room side alone (rays sent from above the device): its table, its XML, its seconds."""
    began = time.perf_counter()
    result = generate_bsdf(
        str(device),
        nsamp=rays,
        basis="kf",
        dim=box,
        nproc=os.cpu_count() or 1,
        params=["-lr", str(BOUNCES), "-ab", "0"],
        front=False,
    )
    seconds = time.perf_counter() - began
    xml = work / f"genbsdf_{rays}.xml"
    rb, tb = work / f"rb_{rays}.dat", work / f"tb_{rays}.dat"
    rb.write_bytes(result.back.reflectance)
    tb.write_bytes(result.back.transmittance)
    wrap = WrapBSDF(basis="kf", correct_solid_angle=True, unit="meter", unlink=True).add_visible(rb=str(rb), tb=str(tb))
    xml.write_bytes(wrap())
    return gonio.foreign.from_klems_xml(xml, side="interior"), xml, seconds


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


SUNS = [(0.0, 0.0), (30.0, 0.0), (45.0, 135.0), (60.0, 250.0), (75.0, 30.0)]  # (theta, phi) deg, from the floor
VIEWS = [(t, p) for t in (0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0) for p in range(0, 360, 30)]


def unit(theta_phi_deg) -> np.ndarray:
    t, p = np.radians(np.asarray(theta_phi_deg, float)).T
    return np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], -1)


def floor_renders(xml: Path, work: Path) -> np.ndarray:
    """``rtrace`` of an up-facing floor of ``xml`` under each sun, from each view: pi f. ``(suns, views)``"""
    views = unit(VIEWS)
    return np.stack([rtrace_floor(xml, unit([sun])[0], views, work / "floor") for sun in SUNS])


def pair_cells(table: gonio.BRDFTable) -> tuple[np.ndarray, np.ndarray]:
    """The cells Radiance reads for each (sun, view): incident the view's, outgoing the sun's. ``2 x (suns, views)``"""
    k = table.incident
    return k.cell_of(unit(VIEWS))[None, :].repeat(len(SUNS), 0), k.cell_of(unit(SUNS))[:, None].repeat(len(VIEWS), 1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rays", default="2000,20000", help="rays per incident Klems cell, comma-separated")
    parser.add_argument("--resolution", type=int, default=128, help="samples per side of the surface")
    args = parser.parse_args()
    rows, renders = [], []
    for name, surface in SURFACES.items():
        with tempfile.TemporaryDirectory(prefix="vs_genbsdf") as tmp:
            work = Path(tmp)
            device, box = genbsdf_device(surface, args.resolution, work)
            counts = sorted(int(r) for r in args.rays.split(","))
            runs = {rays: run_genbsdf(device, box, rays, work) for rays in counts}
            low, high = min(counts), max(counts)
            for rays in counts:
                table, t_gonio = run_gonio(surface, args.resolution, rays)
                first, first_xml, t_genbsdf = runs[rays]
                grazing = table.incident.theta_center > np.radians(80)
                c = cmp.compare(table, "genBSDF", values=first.brdf[..., 0], theta_max=np.radians(60))
                # the floor, drawn by rtrace from both files
                own_xml = gonio.export(table, work / f"gonio_{rays}.xml", "klems").path
                mine, theirs = floor_renders(own_xml, work), floor_renders(first_xml, work)
                i, j = pair_cells(table)
                noise_gonio = np.pi * table.stderr[i, j, 0]
                if low != high:  # genBSDF's variance per pair, from its two runs (module docstring)
                    d = runs[low][0].brdf[i, j, 0] - runs[high][0].brdf[i, j, 0]
                    noise_genbsdf = np.pi * np.abs(d) / np.sqrt(1 + low / high) * np.sqrt(low / rays)
                else:
                    noise_genbsdf = np.full_like(noise_gonio, np.nan)
                spread = float(np.sum((mine - theirs) ** 2) / np.sum(noise_gonio**2 + noise_genbsdf**2))
                norm = np.sqrt(np.sum(mine**2))
                for (ts, ps), a, b, sa, sb in zip(SUNS, mine, theirs, noise_gonio, noise_genbsdf, strict=True):
                    renders += [
                        {
                            "surface": name,
                            "rays_per_cell": rays,
                            "sun_theta": ts,
                            "sun_phi": ps,
                            "view_theta": tv,
                            "view_phi": pv,
                            "pi_f_gonio": round(float(x), 6),
                            "pi_f_genbsdf": round(float(y), 6),
                            "noise_gonio": round(float(u), 6),
                            "noise_genbsdf": round(float(v), 6),
                        }
                        for (tv, pv), x, y, u, v in zip(VIEWS, a, b, sa, sb, strict=True)
                    ]
                rows.append(
                    {
                        "surface": name,
                        "rays_per_cell": rays,
                        "relative_l2": round(c.overall["relative_l2"], 4),
                        "gonio_noise_l2": round(c.overall["noise_l2"], 4),
                        "genbsdf_noise_l2": round(_noise(table, runs, rays), 4),
                        "both_noise_l2": round(float(np.hypot(c.overall["noise_l2"], _noise(table, runs, rays))), 4),
                        "floor_relative_l2": round(float(np.sqrt(np.sum((mine - theirs) ** 2)) / norm), 4),
                        "floor_noise_l2": round(float(np.sqrt(np.sum(noise_gonio**2 + noise_genbsdf**2)) / norm), 4),
                        "floor_spread_over_noise": round(spread, 2),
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
        "cells both sides, equal rays per incident cell, the same cores. The surface faces +z below z = 0, as",
        "genBSDF's manual asks; genBSDF samples the room side alone, and its table is read back from its XML by",
        "gonio (the interior side). Relative L2 over theta_i <= 60 deg.",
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
        "",
        "## The floor in Radiance",
        "",
        f"Both XML files on an up-facing floor (material BSDF, normal +z), lit by a sun 0.5 deg across at {len(SUNS)}",
        f"directions and seen by rtrace from {len(VIEWS)} directions in the room (-ab 0, -ss 0: one pair of cells",
        "each): pi f, the radiance over that of a white Lambertian floor. Relative L2 of gonio's render from",
        "genBSDF's over all suns and views, the noise of both renders (each pair of cells' error, gonio's Monte",
        "Carlo and genBSDF's from its two runs), and their ratio in variance (1: the renders differ by their noise).",
        "",
        "| surface | rays/cell | render rel. L2 | noise of both | spread / noise (variance) |",
        "|---|---|---|---|---|",
        *(
            f"| {r['surface']} | {r['rays_per_cell']:,} | {r['floor_relative_l2']} | {r['floor_noise_l2']} | "
            f"{r['floor_spread_over_noise']} |"
            for r in rows
        ),
    ]
    publish("vs_genbsdf", rows, summary)
    _write_csv("vs_genbsdf_floor", renders)


def _write_csv(name: str, rows: list[dict]) -> None:
    import csv

    from _study import OUT

    with open(OUT / f"{name}.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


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
