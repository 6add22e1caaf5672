"""How well gonio's surfaces hold their promised statistics: the numbers, in one run.

Writes outputs/surface_checks.md (and prints it):
- Gaussian generator over 8 seeds at 512 x 512: measured alpha against the
  target per axis (isotropic, anisotropic, rotated);
- measured D: normalisation, and error against the moment-matched Beckmann;
- traced G1 against Smith-Beckmann per theta_o up to 85 deg;
- V-grooves: D cells and G1 against the V-groove masking;
- brushed: alpha_x / alpha_y against its formula.

    python scripts/surface_checks.py
"""

import time
from pathlib import Path

import numpy as np

from gonio import Heightfield, analyse, measure_masking, measure_ndf, surface_stats
from gonio.binning import ShirleyChiu

OUT = Path("outputs/surface_checks.md")


def gaussian_rows(lines):
    au, av, rot = 0.1, 0.4, np.radians(30)
    cases = [
        ("isotropic alpha 0.3, l = 8 samples", {"correlation_length": 8 / 512, "alpha": 0.3}, (0.3, 0.3), False),
        ("alpha (0.1, 0.4), l = 32 x 8 samples", {"correlation_length": 16 / 512, "alpha": [au, av]}, (au, av), False),
        (
            "alpha (0.1, 0.4) turned 30 deg, grid axes",
            {"correlation_length": 16 / 512, "alpha": [au, av], "rotation": 30.0},
            (np.hypot(au * np.cos(rot), av * np.sin(rot)), np.hypot(au * np.sin(rot), av * np.cos(rot))),
            False,
        ),
        (
            "alpha (0.1, 0.4) turned 30 deg, principal axes",
            {"correlation_length": 16 / 512, "alpha": [au, av], "rotation": 30.0},
            (au, av),
            True,
        ),
    ]
    lines += [
        "## Gaussian generator, 8 seeds, 512 x 512",
        "",
        "| case | target x, y | mean measured | mean error | worst single seed |",
        "|---|---|---|---|---|",
    ]
    for name, kwargs, target, principal in cases:
        got = []
        for seed in range(8):
            st = surface_stats(Heightfield.gaussian(resolution=512, seed=seed, **kwargs))
            got.append(st.alpha_principal if principal else st.alpha)
        got = np.array(got)
        rel = got / np.array(target) - 1
        lines.append(
            f"| {name} | {target[0]:.4f}, {target[1]:.4f} | {got[:, 0].mean():.4f}, {got[:, 1].mean():.4f} | "
            f"{rel.mean(0)[0]:+.2%}, {rel.mean(0)[1]:+.2%} | {np.abs(rel).max():.2%} |"
        )


def ndf_and_masking_rows(lines):
    lines += [
        "",
        "## Gaussian alpha 0.3 (512 x 512, l = 8 samples): D and G1",
        "",
        "| seed | int D cos - 1 | D vs Beckmann, rel. L2 | misplaced area "
        "| G1 vs Smith-Beckmann, <= 70 deg | <= 85 deg | traced vs identity, max z |",
        "|---|---|---|---|---|---|---|",
    ]
    by_theta = []
    for seed in range(4):
        hf = Heightfield.gaussian(resolution=512, correlation_length=8 / 512, alpha=0.3, seed=seed)
        r = analyse(hf, rays=50_000, seed=seed)
        e, m = r.ndf_errors()["Beckmann"], r.masking_errors()["Beckmann"]
        by_theta.append(list(m["by_theta"].values()))
        lines.append(
            f"| {seed} | {r.ndf.normalisation() - 1:.1e} | {e['relative_l2']:.2%} | {e['total_variation']:.2%} | "
            f"{m['max_relative_error_to_70deg']:.2%} | {m['max_relative_error_to_85deg']:.2%} | "
            f"{r.closure()['max_abs_z']:.1f} |"
        )
    theta = list(r.masking_errors()["Beckmann"]["by_theta"])
    lines += [
        "",
        "Worst relative error of Smith-Beckmann G1 over phi, mean over the 4 seeds:",
        "",
        "| theta_o | " + " | ".join(theta) + " |",
        "|---" * (len(theta) + 1) + "|",
        "| error | " + " | ".join(f"{v:+.2%}" for v in np.mean(by_theta, axis=0)) + " |",
    ]


def v_groove_rows(lines):
    lines += [
        "",
        "## V-grooves (8 grooves): D and G1 across the grooves",
        "",
        "| beta | D cells | share each | G1 max abs diff from V-groove masking | max z |",
        "|---|---|---|---|---|",
    ]
    for beta in (30.0, 45.0, 60.0):
        hf = Heightfield.v_grooves(beta, grooves=8)
        part = ShirleyChiu(15)
        ndf = measure_ndf(hf, part)
        cells = np.flatnonzero(ndf.D)
        m = measure_masking(hf, theta_deg=np.arange(0, 90, 5.0), phi_deg=[90, 270], rays=100_000)
        b, t = np.radians(beta), m.theta[:, None]
        ts = np.where(t + b <= np.pi / 2, 1.0, np.minimum(1.0, 2 * np.cos(b) * np.cos(t) / np.cos(t - b)))
        z = (m.G1 - ts) / np.maximum(m.stderr, 1e-12)
        share = ndf.D[cells] * part.projected_solid_angle[cells]
        lines.append(
            f"| {beta:g} | {len(cells)} | {', '.join(f'{s:.6f}' for s in share)} | "
            f"{np.abs(m.G1 - ts).max():.4f} | {np.abs(z).max():.1f} |"
        )


def brushed_rows(lines):
    a, l, L, a_n = 0.25, 16 / 1024, 0.25, 0.05
    expected = np.sqrt((a * l / L) ** 2 + a_n**2) / np.sqrt(a**2 + a_n**2)
    got = [
        surface_stats(
            Heightfield.brushed(
                resolution=1024,
                correlation_length=l,
                along_length=L,
                alpha=a,
                noise_alpha=a_n,
                noise_correlation_length=l / 2,
                seed=s,
            )
        )
        for s in range(4)
    ]
    ratios = [g.alpha[0] / g.alpha[1] for g in got]
    lines += [
        "",
        "## Brushed (heightfields/brushed_aluminium.toml), 4 seeds",
        "",
        f"alpha_x / alpha_y = {np.mean(ratios):.4f} (seeds {', '.join(f'{r:.4f}' for r in ratios)}); "
        f"expected sqrt((a l/L)^2 + a_n^2) / sqrt(a^2 + a_n^2) = {expected:.4f}.",
    ]


def main() -> None:
    start = time.perf_counter()
    lines = ["# Surface checks", ""]
    for rows in (gaussian_rows, ndf_and_masking_rows, v_groove_rows, brushed_rows):
        rows(lines)
    lines += ["", f"({time.perf_counter() - start:.0f} s)"]
    OUT.parent.mkdir(exist_ok=True)
    OUT.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
