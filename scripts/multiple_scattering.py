"""Multiple scattering on rough surfaces, and the models that claim to predict it.

First, where the light single scattering loses goes: Gaussian surfaces of
Beckmann roughness alpha 0.2, 0.5 and 1.0 (256 x 256, correlation length 8
samples), F = 1 mirror facets, up to 16 bounces, four collimated incident
directions. With F = 1 nothing is absorbed, so the white furnace must
close: reflected + trapped + unresolved = 1, and trapped (light still
between facets after the last bounce allowed) must fall towards 0 as
bounces are allowed. One run per surface gives the trapped energy at every
bounce limit k: mirror paths do not depend on the limit, so what a k-bounce
run traps is what the 16-bounce run reflects after bounce k, plus what it
traps. The single-scattering albedo is set beside that of the analytic
Beckmann-Smith model (Walter et al. 2007) for the surface's own alpha.

Then order by order (``effects.brdf_by_order``), on the surfaces of
:data:`STUDY`: alpha 0.3, 0.6 and 1.0 with F = 1, alpha 1 with gold facets
(R, G, B) and with a dielectric of index 1.5 with transmission, each with
``realisations = "auto"`` for a 1% surface error of the total BRDF's lobe
bins, at 8 samples per correlation length, and F = 1 and glass again at 16
(2%) to separate physics from discretisation; theta_i 0 to 85 deg. Against each:
the random walk on the Smith microsurface of the same alpha and facets
(Heitz et al. 2016, ``gonio.smith_walk``, 1 M walks per direction, with
Monte Carlo errors) and, for reflection, Kulla-Conty's added lobe (2017,
``gonio.models.KullaConty``): the energy of each order and the BRDF (BTDF)
of each, in units of both errors.

    python scripts/multiple_scattering.py

Writes outputs/studies/multiple_scattering.csv, multiple_scattering_orders.csv
and multiple_scattering.md; the tables are kept beside them and reused.
About 15 minutes on 2 cores the first time, 4 minutes (the walks) after.
"""

from __future__ import annotations

import time

import numpy as np
from _study import markdown_table, plus_minus, publish, table_for

import gonio
from gonio import models
from gonio.compare import project
from gonio.microfacet import Beckmann
from gonio.smith_walk import ORDERS, SmithWalk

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


STUDY_THETAS = (0.0, 20.0, 40.0, 60.0, 70.0, 80.0, 85.0)
WALKS = 1_000_000
# (alpha, facets, samples per correlation length, surface target): the surfaces set against the models
STUDY = (
    (0.3, "F = 1", 8, 0.01),
    (0.3, "F = 1", 16, 0.02),
    (0.6, "F = 1", 8, 0.01),
    (0.6, "F = 1", 16, 0.02),
    (1.0, "F = 1", 8, 0.01),
    (1.0, "F = 1", 16, 0.02),
    (1.0, "gold", 8, 0.01),
    (1.0, "glass 1.5", 8, 0.01),
    (1.0, "glass 1.5", 16, 0.02),
)
FACETS = {
    "F = 1": {},
    "gold": {"fresnel": "conductor", "material": "Au"},
    "glass 1.5": {"fresnel": "dielectric", "ior": 1.5, "transmission": True},
}


def study_scene(alpha: float, facets: str, samples: int, target: float) -> dict:
    """Beckmann roughness ``alpha``, 32 correlation lengths per period, ``samples`` per correlation length.

    As many realisations as bring every lobe bin of the total BRDF to a
    surface error of ``target`` (``realisations = "auto"``).
    """
    return {
        "surface": {
            "generator": "gaussian",
            "resolution": 32 * samples,
            "correlation_length": 1 / 32,
            "alpha": alpha,
            "realisations": "auto",
        },
        "incident": {"scheme": "directions", "directions": [[t, 0.0] for t in STUDY_THETAS]},
        "receiver": {"resolution": 16},
        "simulation": {
            "rays_per_cell": 100_000,
            "max_bounces": BOUNCES,
            "target_error": target,
            "target_error_kind": "surface",
        },
        "effects": {"brdf_by_order": True, **FACETS[facets]},
    }


def study_name(alpha: float, facets: str, samples: int) -> str:
    short = {"F = 1": "white", "gold": "gold", "glass 1.5": "glass"}[facets]
    return f"multiple_scattering_{short}_a{alpha}_{samples}"


def the_walk(alpha: float, facets: str, table) -> SmithWalk:
    """The Smith microsurface of the same roughness and facets: per channel as the table's."""
    from gonio.effects import Optics
    from gonio.fresnel import Dielectric

    if facets == "glass 1.5":
        return SmithWalk(Beckmann(alpha), fresnel=Dielectric(1.5), transmission=True)
    optics = Optics.from_effects(gonio.Scene.from_toml_text(table.scene).effects)
    return SmithWalk(Beckmann(alpha), fresnel=optics.fresnel)


def kulla_conty(alpha: float, facets: str, channel: int, table):
    """Kulla-Conty over height-correlated Beckmann-Smith with the table's Fresnel term; None for glass."""
    from gonio.effects import Optics

    if facets == "glass 1.5":
        return None
    optics = Optics.from_effects(gonio.Scene.from_toml_text(table.scene).effects)
    fresnel = None if optics.fresnel is None else optics.fresnel[channel]
    return models.KullaConty(models.MicrofacetBRDF(Beckmann(alpha), fresnel=fresnel, masking="height-correlated"))


def metrics(f, s, g, e, P, lobe) -> tuple[float, float, int]:
    """Relative L2 of ``f`` against ``g`` (``P``-weighted) and chi2/dof in units of ``hypot(s, e)`` over ``lobe``."""
    l2 = float(np.sqrt(np.sum((f - g) ** 2 * P) / np.sum(g**2 * P)))
    with np.errstate(divide="ignore", invalid="ignore"):  # outside the lobe bins
        z = ((f - g) / np.hypot(s, e))[lobe]
    return l2, float(np.mean(z**2)), int(lobe.sum())


def study_rows() -> tuple[list[dict], dict]:
    """Every surface of :data:`STUDY` against the walk and Kulla-Conty: a row per (surface, theta_i, side, order)."""
    from gonio.estimate import lobe_bins
    from gonio.smith_walk import walk_table

    rows, tables = [], {}
    for alpha, facets, samples, target in STUDY:
        table, seconds = table_for(study_name(alpha, facets, samples), study_scene(alpha, facets, samples, target))
        tables[(alpha, facets, samples)] = table
        walk = the_walk(alpha, facets, table)
        began = time.perf_counter()
        walked = walk_table(walk, table.incident, table.outgoing, WALKS, np.random.default_rng(1))
        walk_seconds = time.perf_counter() - began
        P = table.outgoing.projected_solid_angle
        split = table.target_split or {}
        sides = [("reflected", "brdf", "stderr", "reflected")]
        if table.btdf is not None:
            sides.append(("transmitted", "btdf", "btdf_stderr", "transmitted"))
        channels = range(len(table.channels))
        kc = {c: kulla_conty(alpha, facets, c, table) for c in channels}
        kc_ms = {}
        for c, model in kc.items():
            if model is not None:
                kc_ms[c] = project(model, table.incident, table.outgoing) - project(
                    model.base, table.incident, table.outgoing
                )
        for side, f_name, w_name, energy_name in sides:
            for c in channels:
                for k in range(ORDERS + 1):  # orders 1, 2, >= 3, and all
                    part = table if k == ORDERS else table.order(k + 1)
                    f = getattr(part, f_name)[..., c]
                    s = (part.stderr_surface if f_name == "brdf" else part.btdf_stderr_surface)[..., c]
                    g, e = walked[f_name][..., k, c], walked[w_name][..., k, c]
                    lobe = lobe_bins(g[..., None], P)[..., 0] & (s > 0) & (e > 0)
                    we = walked["energy" if f_name == "brdf" else "transmitted"][:, k, c]
                    we_s = walked[("energy" if f_name == "brdf" else "transmitted") + "_stderr"][:, k, c]
                    for i, theta in enumerate(STUDY_THETAS):
                        l2, chi2, bins = metrics(f[i], s[i], g[i], e[i], P, lobe[i])
                        row = {
                            "alpha": alpha,
                            "facets": facets,
                            "samples_per_l": samples,
                            "channel": str(table.channels[c]),
                            "side": side,
                            "order": ("1", "2", ">=3", "all")[k],
                            "theta_i": theta,
                            "energy": float(part.energy[energy_name][i, c]),
                            "energy_stderr_surface": float(part.energy_stderr_surface[energy_name][i, c]),
                            "heitz_energy": float(we[i]),
                            "heitz_energy_stderr": float(we_s[i]),
                            "heitz_l2": l2,
                            "heitz_chi2": chi2,
                            "lobe_bins": bins,
                            "realisations": split.get("realisations", np.nan),
                            "seconds": seconds,
                            "walk_seconds": walk_seconds,
                        }
                        if k == 1 and side == "reflected":  # orders >= 2 together, against both models
                            row |= beyond_first(table, walked, kc_ms.get(c), c, i, P)
                        rows.append(row)
    return rows, tables


def beyond_first(table, walked: dict, kc: np.ndarray | None, c: int, i: int, P: np.ndarray) -> dict:
    """Orders >= 2 of the traced BRDF against the walk's and Kulla-Conty's added lobe, over the walk's lobe bins.

    The traced errors of orders 2 and >= 3 are combined in quadrature, and so
    are the walk's (a walk escapes once, so its two are anti-correlated: a
    little conservative).
    """
    from gonio.estimate import lobe_bins

    second, third = table.order(2), table.order(3)
    f = second.brdf[i, :, c] + third.brdf[i, :, c]
    s = np.hypot(second.stderr_surface[i, :, c], third.stderr_surface[i, :, c])
    g = walked["brdf"][i, :, 1, c] + walked["brdf"][i, :, 2, c]
    e = np.hypot(walked["stderr"][i, :, 1, c], walked["stderr"][i, :, 2, c])
    lobe = lobe_bins(g[None, :, None], P)[0, :, 0] & (s > 0) & (e > 0)
    l2, chi2, _ = metrics(f, s, g, e, P, lobe)
    out = {"traced_energy_2plus": float(f @ P), "heitz_l2_2plus": l2, "heitz_chi2_2plus": chi2}
    if kc is not None:
        l2, chi2, _ = metrics(f, s, kc[i], np.zeros_like(s), P, lobe)
        out |= {"kc_energy_2plus": float(kc[i] @ P), "kc_l2_2plus": l2, "kc_chi2_2plus": chi2}
    return out


def mesh_check(tables: dict) -> list[str]:
    """The traced tables of 8 and 16 samples per correlation length against each other, order by order."""
    lines = [
        "| facets | side | order | 8 vs 16 samples per l: rms z (bins with both errors) "
        "| energy, 8 / 16 (theta_i 0, 40, 70) |",
        "|---|---|---|---|---|",
    ]
    for (alpha, facets, samples), fine in tables.items():
        if samples != 16:
            continue
        coarse = tables[(alpha, facets, 8)]
        for side, f_name, s_name, e_name in (
            ("reflected", "brdf", "stderr_surface", "reflected"),
            ("transmitted", "btdf", "btdf_stderr_surface", "transmitted"),
        ):
            if getattr(fine, f_name) is None:
                continue
            for k, order in enumerate(("1", "2", ">=3")):
                a, b = coarse.order(k + 1), fine.order(k + 1)
                s = np.hypot(getattr(a, s_name), getattr(b, s_name))
                seen = (s > 0) & (getattr(a, f_name) > 0) & (getattr(b, f_name) > 0)
                z = ((getattr(a, f_name) - getattr(b, f_name)) / np.where(seen, s, 1.0))[seen]
                at = [STUDY_THETAS.index(t) for t in (0.0, 40.0, 70.0)]
                energies = ", ".join(f"{a.energy[e_name][i, 0]:.4f} / {b.energy[e_name][i, 0]:.4f}" for i in at)
                lines.append(
                    f"| {facets}, alpha {alpha:g} | {side} | {order} | {np.sqrt(np.mean(z**2)):.2f} "
                    f"({seen.sum()}) | {energies} |"
                )
    return lines


def cases(rows: list[dict]):
    """Each (surface, side, theta_i) of the study's rows, in order: its name, side, theta and rows by order."""
    keyed = {
        (r["alpha"], r["facets"], r["samples_per_l"], r["channel"], r["side"], r["theta_i"], r["order"]): r
        for r in rows
    }
    for key in sorted({k[:6] for k in keyed}, key=lambda k: (k[1], k[0], k[2], k[3], k[4], k[5])):
        alpha, facets, samples, channel, side, theta = key
        name = f"{facets}{'' if channel == '1' else ' ' + channel}, alpha {alpha:g}, {samples}/l"
        yield name, side, theta, {o: keyed[(*key, o)] for o in ("1", "2", ">=3", "all")}


def case_table(rows: list[dict], header: list[str], cells) -> list[str]:
    """A Markdown table of one line per :func:`cases` entry: ``cells(rows by order)`` after its name, side, theta."""
    columns = ["surface", "side", "theta_i", *header]
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    for name, side, theta, by in cases(rows):
        lines.append(f"| {name} | {side} | {theta:g} | " + " | ".join(cells(by)) + " |")
    return lines


def energy_lines(rows: list[dict]) -> list[str]:
    """Energy of each order, traced (+- surface error) against the walk (+- Monte Carlo error)."""

    def cells(by):
        out = [
            f"{plus_minus(r['energy'], r['energy_stderr_surface'])} / "
            f"{plus_minus(r['heitz_energy'], r['heitz_energy_stderr'])}"
            for r in (by["1"], by["2"], by[">=3"])
        ]
        kc = by["2"].get("kc_energy_2plus")
        return [*out, "-" if kc is None else f"{kc:.4f}"]

    header = [f"order {o}: traced / Heitz" for o in ("1", "2", ">= 3")] + ["orders >= 2: Kulla-Conty"]
    return case_table(rows, header, cells)


def brdf_lines(rows: list[dict]) -> list[str]:
    """The BRDF (BTDF) by order against the walk: relative L2 and chi2/dof over the walk's lobe bins."""

    def cells(by):
        out = [pair(by[o], "heitz") for o in ("1", "2", ">=3", "all")]
        return [*out, pair(by["2"], "heitz", "_2plus"), pair(by["2"], "kc", "_2plus")]

    header = ["order 1", "order 2", "order >= 3", "all", "orders >= 2", "orders >= 2 against Kulla-Conty"]
    return case_table(rows, header, cells)


def pair(row: dict, model: str, suffix: str = "") -> str:
    """``L2, chi2/dof`` of a row against ``model``, "-" where there is none (no model, or no lobe bins)."""
    l2, chi2 = row.get(f"{model}_l2{suffix}"), row.get(f"{model}_chi2{suffix}")
    if l2 is None:
        return "-"
    return f"{l2:.1%}, " + (f"{chi2:.3g}" if np.isfinite(chi2) else "-")


def where_lines(rows: list[dict]) -> list[str]:
    """Where each model holds (chi2/dof below 2) and where it fails, per surface, side and order (first channel)."""
    lines = []
    cases = [(o, "heitz", "", "Heitz") for o in ("1", "2", ">=3", "all")]
    cases += [("2", "heitz", "_2plus", "Heitz"), ("2", "kc", "_2plus", "Kulla-Conty")]
    for alpha, facets, samples, _ in STUDY:
        mine = [r for r in rows if (r["alpha"], r["facets"], r["samples_per_l"]) == (alpha, facets, samples)]
        for side in ("reflected", "transmitted"):
            for order, model, suffix, name in cases:
                chi2 = f"{model}_chi2{suffix}"
                these = [
                    r
                    for r in mine
                    if (r["side"], r["order"], r["channel"]) == (side, order, mine[0]["channel"])
                    and np.isfinite(r.get(chi2, np.nan))
                ]
                if not these:
                    continue
                held = [f"{r['theta_i']:g}" for r in these if r[chi2] < 2]
                worst = max(these, key=lambda r: r[chi2])
                what = ">= 2" if suffix else order
                lines.append(
                    f"- {facets}, alpha {alpha:g}, {samples}/l, {side}, order {what}, {name}: holds (chi2/dof < 2) "
                    f"at {', '.join(held) or 'no'} deg; worst at {worst['theta_i']:g} deg, chi2/dof "
                    f"{worst[chi2]:.3g}, L2 {worst[f'{model}_l2{suffix}']:.1%}"
                )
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
    study, tables = study_rows()
    runs = []
    for alpha, facets, samples, target in STUDY:
        r = next(x for x in study if (x["alpha"], x["facets"], x["samples_per_l"]) == (alpha, facets, samples))
        runs.append(
            f"{facets}, alpha {alpha:g}, {samples}/l: {r['realisations']} realisations for a {target:.0%} surface "
            f"error, {r['seconds']:.0f} s traced, {r['walk_seconds']:.0f} s walked"
        )
    summary = [
        "# Multiple scattering on rough surfaces, against the models that claim to predict it",
        "",
        "## Where the light single scattering loses goes (white furnace)",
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
        "## Order by order against Heitz et al. (2016) and Kulla-Conty (2017)",
        "",
        "Gaussian surfaces of Beckmann roughness alpha, 32 correlation lengths per period, 8 or 16 samples per "
        f"correlation length, up to {BOUNCES} bounces, `brdf_by_order`, the Shirley-Chiu 16 x 16 receiver; "
        '`realisations = "auto"` for the surface error of the total BRDF\'s lobe bins named below. Facets: F = 1, '
        "gold (Johnson & Christy, R G B at 700, 546.1, 435.8 nm) and a dielectric of index 1.5 with transmission "
        "(BTDF over directions inside it, in flux). Heitz: the random walk on the Smith microsurface of the same "
        f"Beckmann alpha and facets (`gonio.smith_walk`), {WALKS:,} walks per direction, binned on the same cells. "
        "Kulla-Conty: its added lobe over height-correlated Beckmann-Smith with the same Fresnel term (it has no "
        "model of transmission here).",
        "",
        *[f"- {line}" for line in runs],
        "",
        "### Energy by order",
        "",
        "Traced +- its surface error (reflected order >= 3: the sum of its bounces' errors, a bound; transmitted: "
        "each order's own); Heitz +- its Monte Carlo error.",
        "",
        *energy_lines(study),
        "",
        "### The BRDF by order",
        "",
        "Each cell: relative L2 (weighted by the cells' projected solid angles) and chi2/dof in units of the traced "
        "surface error and the walk's Monte Carlo error combined, over the walk's lobe bins (90% of its energy). "
        "'Orders >= 2': the traced orders 2 and >= 3 together against the walk's, over the walk's lobe bins of "
        "those orders (the errors of the two orders combined in quadrature); Kulla-Conty: the same traced orders "
        "against its added lobe, in units of the traced errors alone.",
        "",
        *brdf_lines(study),
        "",
        "### Where each holds",
        "",
        *where_lines(study),
        "",
        "### Physics or discretisation: the mesh refined",
        "",
        "The same surfaces traced at 8 and 16 samples per correlation length, order by order, against each "
        "other in units of their combined surface errors (1 if they agree).",
        "",
        *mesh_check(tables),
    ]
    publish("multiple_scattering", rows, summary)
    import csv

    from _study import OUT

    with open(OUT / "multiple_scattering_orders.csv", "w", newline="") as f:
        fields = list(dict.fromkeys(k for r in study for k in r))
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        writer.writerows(study)
    print("\n".join(summary))


if __name__ == "__main__":
    main()
