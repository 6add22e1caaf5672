"""Multiple scattering on mirror facets: where the light single scattering loses goes, bounce by bounce.

Gaussian surfaces of Beckmann roughness alpha 0.2, 0.5 and 1.0 (256 x 256,
correlation length 8 samples), F = 1 mirror facets, up to 16 bounces, four
collimated incident directions. With F = 1 nothing is absorbed, so the white
furnace must close: reflected + trapped + unresolved = 1, and trapped (light
still between facets after the last bounce allowed) must fall towards 0 as
bounces are allowed. One run per surface gives the trapped energy at every
bounce limit k: mirror paths do not depend on the limit, so what a k-bounce
run traps is what the 16-bounce run reflects after bounce k, plus what it traps.

The single-scattering albedo is set beside that of the analytic
Beckmann-Smith model (Walter et al. 2007) for the surface's own alpha: the
energy it lacks is what multiple-scattering models restore (Heitz et al. 2016).

Then the energy of each order on surfaces of alpha 1 (8 realisations, 8 and
16 samples per correlation length, with surface errors) against the random
walk on the Smith microsurface of Heitz et al. (``gonio.smith_walk``, 1 M
walks per direction, with Monte Carlo errors).

    python scripts/multiple_scattering.py

Writes outputs/studies/multiple_scattering.csv and .md.
"""

from __future__ import annotations

import numpy as np
from _study import markdown_table, publish, table_for

from gonio import models
from gonio.compare import project
from gonio.microfacet import Beckmann
from gonio.smith_walk import ORDERS, SmithWalk
from gonio.vec import spherical

ALPHAS = (0.2, 0.5, 1.0)
THETAS = (0.0, 40.0, 70.0, 80.0)
BOUNCES = 16
RESOLUTION = 256


def scene(alpha: float) -> dict:
    return {
        "surface": {
            "generator": "gaussian",
            "resolution": RESOLUTION,
            "correlation_length": 8 / RESOLUTION,
            "alpha": alpha,
        },
        "incident": {"scheme": "directions", "directions": [[t, 0.0] for t in THETAS]},
        "receiver": {"resolution": 16},
        "simulation": {"rays_per_cell": 200_000, "max_bounces": BOUNCES},
    }


def findings(rows: list[dict]) -> list[str]:
    """What the rows say, in numbers."""
    lines = []
    for alpha in ALPHAS:
        mine = [r for r in rows if r["alpha"] == alpha]
        lost = {r["theta_i"]: r["trapped_1"] for r in mine}
        worst = max(lost, key=lost.get)
        second = sum(r["bounce_2"] for r in mine) / max(sum(lost.values()), 1e-300)
        lines.append(
            f"- alpha {alpha}: single scattering traps {min(lost.values()):.1%} to {max(lost.values()):.1%} "
            f"(most at theta_i = {worst:g} deg); the second bounce returns {second:.0%} of it; "
            f"first bounce minus Beckmann-Smith: "
            + ", ".join(f"{r['bounce_1'] - r['smith_single']:+.4f}" for r in mine)
            + " at "
            + ", ".join(f"{t:g}" for t in THETAS)
            + " deg."
        )
    lines.append(
        "\nWhere the simulated first bounce exceeds Beckmann-Smith (grazing incidence on rough surfaces), "
        "uncorrelated Smith masking over-counts shadowing: a real surface's masking and shadowing are "
        "correlated through height."
    )
    return lines


ORDER_THETAS = (0.0, 40.0, 70.0)
WALKS = 1_000_000


def order_scene(samples: int) -> dict:
    """Beckmann roughness 1, 32 correlation lengths per period, ``samples`` per correlation length."""
    res = 32 * samples
    return {
        "surface": {
            "generator": "gaussian",
            "resolution": res,
            "correlation_length": 1 / 32,
            "alpha": 1.0,
            "realisations": 8,
        },
        "incident": {"scheme": "directions", "directions": [[t, 0.0] for t in ORDER_THETAS]},
        "receiver": {"resolution": 16},
        "simulation": {"rays_per_cell": 800_000, "max_bounces": BOUNCES},
        "effects": {"brdf_by_order": True},
    }


def against_heitz() -> list[str]:
    """Energy by order (1, 2, >= 3), traced (two meshes) and walked, as a Markdown table."""
    traced = {}
    for samples in (8, 16):
        table, _ = table_for(f"multiple_scattering_orders_{samples}", order_scene(samples))
        e, s = table.energy["by_bounce"][..., 0], table.energy_stderr_surface["by_bounce"][..., 0]
        traced[samples] = (
            np.stack([e[:, 0], e[:, 1], e[:, 2:].sum(1)], 1),
            np.stack([s[:, 0], s[:, 1], np.sqrt((s[:, 2:] ** 2).sum(1))], 1),
        )
    walk, rng = SmithWalk(Beckmann(1.0)), np.random.default_rng(0)
    lines = [
        "| theta_i | order | traced, 8 samples per l | traced, 16 samples per l | Heitz 2016 (Beckmann 1) |",
        "|---|---|---|---|---|",
    ]
    for i, theta in enumerate(ORDER_THETAS):
        _, order, _ = walk.scatter(np.repeat(spherical(np.radians(theta), 0.0)[None], WALKS, 0), rng)
        share = np.bincount(np.minimum(order, ORDERS), minlength=ORDERS + 1)[1:] / WALKS
        error = np.sqrt(share * (1 - share) / WALKS)
        for k, name in enumerate(("1", "2", ">= 3")):
            cells = [f"{traced[n][0][i, k]:.4f} +- {traced[n][1][i, k]:.4f}" for n in (8, 16)]
            lines.append(f"| {theta:g} | {name} | {cells[0]} | {cells[1]} | {share[k]:.4f} +- {error[k]:.4f} |")
    return lines


def brdf_against_heitz() -> list[str]:
    """The traced BRDF of alpha 1 against the walk's on the same cells, order by order and in all."""
    from gonio.estimate import lobe_bins
    from gonio.smith_walk import walk_table

    lines = [
        "| theta_i | order | relative L2, 8 / 16 samples per l | chi2/dof, 8 / 16 samples per l | lobe bins |",
        "|---|---|---|---|---|",
    ]
    walk = SmithWalk(Beckmann(1.0))
    found = {}
    for samples in (8, 16):
        table, _ = table_for(f"multiple_scattering_orders_{samples}", order_scene(samples))
        walked = walk_table(walk, table.incident, table.outgoing, WALKS, np.random.default_rng(1))
        P = table.outgoing.projected_solid_angle
        traced = [(table.by_order["brdf"][:, k, :, 0], table.by_order["stderr_surface"][:, k, :, 0]) for k in range(3)]
        traced.append((table.brdf[..., 0], table.stderr_surface[..., 0]))
        for k, (f, s) in enumerate(traced):
            g, e = walked["brdf"][..., k], walked["stderr"][..., k]
            lobe = lobe_bins(g[..., None], P)[..., 0] & (s > 0) & (e > 0)
            for i in range(len(ORDER_THETAS)):
                l2 = np.sqrt(np.sum((f[i] - g[i]) ** 2 * P) / np.sum(g[i] ** 2 * P))
                z = ((f[i] - g[i]) / np.hypot(s[i], e[i]))[lobe[i]]
                found.setdefault((i, k), []).append((l2, np.mean(z**2), lobe[i].sum()))
    for (i, k), ((l2a, ca, n), (l2b, cb, _)) in sorted(found.items()):
        name = ("1", "2", ">= 3", "all")[k]
        lines.append(f"| {ORDER_THETAS[i]:g} | {name} | {l2a:.1%} / {l2b:.1%} | {ca:.2f} / {cb:.2f} | {n} |")
    return lines


def main() -> None:
    rows = []
    for alpha in ALPHAS:
        table, seconds = table_for(f"multiple_scattering_a{alpha}", scene(alpha))
        e = {k: v[..., 0] for k, v in table.energy.items()}  # one channel
        closure = np.abs(table.energy_closure()).max()
        smith = project(models.MicrofacetBRDF(models.Beckmann(alpha)), table.incident, table.outgoing)
        smith_albedo = smith @ table.outgoing.projected_solid_angle
        beyond = e["by_bounce"][:, ::-1].cumsum(axis=1)[:, ::-1]  # reflected after bounce k - 1, k = 1..16
        for i, theta in enumerate(THETAS):
            trapped_at = [beyond[i, k] + e["trapped"][i] for k in (1, 2, 4)]  # a k-bounce run traps this
            rows.append(
                {
                    "alpha": alpha,
                    "theta_i": theta,
                    "bounce_1": e["by_bounce"][i, 0],
                    "bounce_2": e["by_bounce"][i, 1],
                    "bounce_3": e["by_bounce"][i, 2],
                    "bounce_4_16": e["by_bounce"][i, 3:].sum(),
                    "reflected": e["reflected"][i],
                    "trapped_1": trapped_at[0],
                    "trapped_2": trapped_at[1],
                    "trapped_4": trapped_at[2],
                    "trapped_16": e["trapped"][i],
                    "unresolved": e["unresolved"][i],
                    "smith_single": smith_albedo[i],
                    "closure": closure,
                    "seconds": seconds,
                }
            )
    columns = {
        "alpha": lambda r: r["alpha"],
        "theta_i": lambda r: f"{r['theta_i']:g}",
        "bounce 1": lambda r: f"{r['bounce_1']:.4f}",
        "Beckmann-Smith single": lambda r: f"{r['smith_single']:.4f}",
        "bounce 2": lambda r: f"{r['bounce_2']:.4f}",
        "bounce 3": lambda r: f"{r['bounce_3']:.4f}",
        "bounces 4-16": lambda r: f"{r['bounce_4_16']:.4f}",
        "reflected": lambda r: f"{r['reflected']:.6f}",
        "trapped at 1 / 2 / 4 / 16 bounces": lambda r: " / ".join(
            f"{r[k]:.1e}" for k in ("trapped_1", "trapped_2", "trapped_4", "trapped_16")
        ),
        "unresolved": lambda r: f"{r['unresolved']:.1e}",
    }
    closure = max(r["closure"] for r in rows)
    summary = [
        "# Multiple scattering on mirror facets (white furnace)",
        "",
        f"Gaussian surfaces {RESOLUTION} x {RESOLUTION}, correlation length 8 samples, F = 1 mirror facets, "
        f"up to {BOUNCES} bounces, 200,000 rays per direction; energy split by bounce order (`/energy/by_bounce`). "
        f"Worst |reflected + trapped + unresolved - 1| over all rows: {closure:.1e}. "
        "'Beckmann-Smith single': the albedo of the analytic single-scattering model for the same alpha, "
        "projected onto the same cells.",
        "",
        markdown_table(rows, columns),
        "",
        *findings(rows),
        "",
        "Seconds per surface: " + ", ".join(f"alpha {r['alpha']}: {r['seconds']:.1f}" for r in rows[:: len(THETAS)]),
        "",
        "## Energy by order against the Smith random walk (Heitz et al. 2016)",
        "",
        "Gaussian surfaces of alpha 1, 8 realisations x 100,000 rays per direction, 16 bounces, F = 1; "
        f"the walk on the Smith microsurface of Beckmann 1, {WALKS:,} walks per direction. Traced: +- the "
        "surface error; walked: +- the Monte Carlo error.",
        "",
        *against_heitz(),
        "",
        "The BRDF on the same cells (Shirley-Chiu 16 x 16 receiver), by order (`effects.brdf_by_order`): the "
        "traced table against the walk's, 1,000,000 walks per direction; chi2/dof in units of the traced surface "
        "error and the walk's Monte Carlo error combined, over the walk's lobe bins (90% of its energy).",
        "",
        *brdf_against_heitz(),
    ]
    publish("multiple_scattering", rows, summary)
    print("\n".join(summary))


if __name__ == "__main__":
    main()
