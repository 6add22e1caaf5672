"""What the studies share: simulate a scene once (reusing its table), and write CSV and Markdown."""

from __future__ import annotations

import csv
import math
import time
from pathlib import Path

import gonio

OUT = Path(__file__).resolve().parents[1] / "outputs" / "studies"


def table_for(name: str, raw: dict, fresh: bool = False) -> tuple[gonio.BRDFTable, float]:
    """The table of scene ``raw`` in ``outputs/studies/<name>.h5``, simulated if missing; and its seconds."""
    OUT.mkdir(parents=True, exist_ok=True)
    path = OUT / f"{name}.h5"
    scene = gonio.Scene.from_dict(raw)
    if path.exists() and not fresh:
        table = gonio.BRDFTable.load(path)
        written = table.target_split.get("scene", table.scene)  # "auto" realisations: the scene before they resolved
        if written == scene.to_toml() and table.complete:
            return table, float(table.stats["seconds"].sum())
    began = time.perf_counter()
    table = gonio.simulate(scene)
    seconds = time.perf_counter() - began
    table.save(path, overwrite=True)
    return table, seconds


def publish(name: str, rows: list[dict], summary: list[str]) -> None:
    """Write ``rows`` to ``outputs/studies/<name>.csv`` and the Markdown ``summary`` lines to ``<name>.md``."""
    OUT.mkdir(parents=True, exist_ok=True)
    with open(OUT / f"{name}.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    text = [*summary, "", f"Produced by `python scripts/{name}.py`; the rows are in `{name}.csv`."]
    (OUT / f"{name}.md").write_text("\n".join(text) + "\n")
    print(f"wrote {OUT / name}.csv and .md")


def markdown_table(rows: list[dict], columns: dict) -> str:
    """``columns``: header -> function of a row giving its cell text."""
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(str(f(r)) for f in columns.values()) + " |" for r in rows]
    return "\n".join(lines)


def plus_minus(value: float, error: float, scale: float = 1.0) -> str:
    """``value +- error`` with the error to two significant figures and the value to the same place."""
    value, error = value * scale, error * scale
    if not (error > 0 and math.isfinite(error)):
        return f"{value:.4g} +- ?"
    places = max(0, 1 - math.floor(math.log10(error)))
    return f"{value:.{places}f} +- {error:.{places}f}"


def fitted_text(fit, angles=("rotation",)) -> str:
    """A fit's parameters with their standard errors (angles in degrees)."""
    return ", ".join(
        f"{p} = {plus_minus(v, fit.stderr.get(p, float('nan')), math.degrees(1) if p in angles else 1.0)}"
        + (" deg" if p in angles else "")
        for p, v in fit.params.items()
        if p in fit.stderr
    )
