"""What the accuracy of a model comparison costs in time: projection error against quadrature grid.

A table entry is a cell average (DESIGN §3), so every comparison and fit
integrates the model over pairs of cells. For the default table layout
(Shirley-Chiu 8 x 8 incident, 32 x 32 outgoing) and Beckmann-Smith lobes of
alpha 0.1 (near-mirror), 0.4 and GGX 0.4, this times the projection at
node grids 12 to 96 and measures its relative L2 error against a 128 grid,
with the same P_i P_j weights the metrics use. It also times the model
evaluations against Lambert (the cost of the bookkeeping alone) on the same
nodes, as a ratio measured in one run.

    python scripts/projection_cost.py

Writes outputs/studies/projection_cost.{csv,md}.
"""

from __future__ import annotations

import time

import numpy as np
from _study import OUT, markdown_table, publish

from gonio import compare
from gonio import models as m
from gonio.binning import ShirleyChiu

GRIDS = (12, 24, 48, 96)
REFERENCE = 128
MODELS = {
    "beckmann 0.1": m.MicrofacetBRDF(m.Beckmann(0.1)),
    "beckmann 0.4": m.MicrofacetBRDF(m.Beckmann(0.4)),
    "ggx 0.4": m.MicrofacetBRDF(m.GGX(0.4)),
}


def timed(model, incident, outgoing, grid):
    began = time.perf_counter()
    values = compare.project(model, incident, outgoing, grid=grid)
    return values, time.perf_counter() - began


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    incident, outgoing = ShirleyChiu(8), ShirleyChiu(32)
    P = incident.projected_solid_angle[:, None] * outgoing.projected_solid_angle[None, :]
    rows = []
    for name, model in MODELS.items():
        reference, _ = timed(model, incident, outgoing, REFERENCE)
        for grid in GRIDS:
            values, seconds = timed(model, incident, outgoing, grid)
            _, lambert = timed(m.Lambert(), incident, outgoing, grid)
            error = np.sqrt(np.sum(P * (values - reference) ** 2) / np.sum(P * reference**2))
            k_in, k_out = compare.nodes_per_side(incident, grid), compare.nodes_per_side(outgoing, grid)
            pairs = incident.n * k_in**2 * outgoing.n * k_out**2
            rows.append(
                {
                    "model": name,
                    "grid": grid,
                    "k_in": k_in,
                    "k_out": k_out,
                    "node_pairs": pairs,
                    "seconds": round(seconds, 3),
                    "ns_per_pair": round(1e9 * seconds / pairs, 1),
                    "cost_vs_lambert": round(seconds / lambert, 1),
                    "relative_l2_error": float(f"{error:.3g}"),
                }
            )
            print(f"{name}: grid {grid:3d} (k {k_in} x {k_out}): {seconds:6.2f} s, error {error:.2e}", flush=True)
    columns = {
        "model": lambda r: r["model"],
        "grid": lambda r: r["grid"],
        "nodes per side (in, out)": lambda r: f"{r['k_in']}, {r['k_out']}",
        "node pairs": lambda r: f"{r['node_pairs']:,}",
        "seconds": lambda r: r["seconds"],
        "ns per pair": lambda r: r["ns_per_pair"],
        "x Lambert": lambda r: r["cost_vs_lambert"],
        "relative L2 error": lambda r: r["relative_l2_error"],
    }
    publish(
        "projection_cost",
        rows,
        [
            "# Projection of a model onto a table's cells: error against time",
            "",
            f"Shirley-Chiu 8 x 8 incident and 32 x 32 outgoing cells; error against a {REFERENCE} grid, "
            "weighted by P_i P_j; 'x Lambert': time over that of Lambert on the same nodes "
            "(the cost of the bookkeeping alone). The default grid is "
            f"{compare.GRID}.",
            "",
            markdown_table(rows, columns),
        ],
    )


if __name__ == "__main__":
    main()
