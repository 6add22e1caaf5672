"""Command line, the commands that trace: ``gonio simulate | sweep | plan``.

Their options are built in :func:`gonio.cli.build_parser`; no physics here
(:mod:`gonio.run`). An interrupted run says in one line where its finished
cells are kept, and exits with 128 + the signal.
"""

from __future__ import annotations

import copy
import itertools
import re
import sys
import time
import tomllib
from pathlib import Path

import numpy as np

from .checkpoint import partial_path
from .errors import GonioError, Interrupted
from .files import beside, write_atomically
from .output import written_for
from .plan import make_plan
from .run import realisation_seconds, simulate, simulate_many, work_out
from .scene import Scene
from .simulate import BATCH, calibrate
from .summary import json_text, print_run, split_line, table_info
from .table import BRDFTable, cells_done
from .threads import resolve_threads

DEFAULT_OUTPUT = Path("outputs/default.h5")


def exit_code(err: KeyboardInterrupt) -> int:
    """128 + the signal that stopped the run: 130 for Ctrl-C, 143 for SIGTERM."""
    return err.exit_code if isinstance(err, Interrupted) else 130


def plan(args) -> int:
    scene = Scene.default() if args.scene is None else Scene.from_toml(args.scene)
    scene = scene.replace(rays_per_cell=args.rays, threads=args.threads)
    split = None
    if scene.surface.get("realisations") != "auto":
        plan = make_plan(scene, BATCH)
    elif args.no_calibrate:  # one surface until the run works the number out
        plan = make_plan(scene.resolved(1, scene.simulation["rays_per_cell"]), BATCH)
        plan.advice = ["realisations 'auto': worked out by a calibration at the start of the run"]
    else:
        split, calibration = work_out(scene)
        scene = scene.resolved(split["realisations"], split["rays_per_realisation"])
        plan = make_plan(scene, BATCH).calibrated(calibration)
        plan.advice = [split_line(split)]
    if not args.no_calibrate and split is None:
        calibration = calibrate(scene)
        if scene.simulation.get("target_error_kind") == "surface":  # the advice may trade rays for realisations
            calibration["realisation_seconds"] = realisation_seconds(scene)
        plan.calibrated(calibration)
    if args.json:
        print(json_text(plan.to_dict() | ({"target_split": split} if split else {}), indent=2))
        return 0
    print(f"scene: {scene.source}")
    print("\n".join(plan.lines()))
    return 0


def simulate_command(args) -> int:
    scene = Scene.default() if args.scene is None else Scene.from_toml(args.scene)
    scene = scene.replace(rays_per_cell=args.rays, threads=args.threads, seed=args.seed)
    if args.output is not None:
        output = Path(args.output)
    else:
        output = DEFAULT_OUTPUT if args.scene is None else Path("outputs") / (Path(args.scene).stem + ".h5")
    kept = _cells_done(partial_path(output)) if args.resume else None
    start = time.perf_counter()
    try:
        table = simulate(
            scene,
            progress=not args.quiet,
            output=output,
            resume=args.resume,
            overwrite=args.overwrite,
            scheduler=args.scheduler,
        )
    except KeyboardInterrupt as err:
        _interrupted([output])
        return exit_code(err)
    seconds = time.perf_counter() - start
    if args.report:
        from .report import report_html

        write_atomically(beside(output, ".html"), report_html(table, str(output)).encode("utf-8"), True)
    if args.json:
        print(json_text({"output": str(output), "seconds": seconds, **table_info(table)}, indent=2))
    elif not args.quiet:  # quiet: warnings and errors alone
        print_run(table, scene, output, seconds, _executor(args.scheduler, scene), kept)
    return 0


def _cells_done(partial: Path) -> np.ndarray | None:
    """Which cells a partial file already holds; None if there is none or it cannot be read (simulate says why)."""
    try:
        return cells_done(partial)
    except GonioError:
        return None


def _executor(scheduler: str | None, scene: Scene) -> str:
    return f"{resolve_threads(scene.simulation['threads'])} threads" if scheduler is None else f"Dask {scheduler}"


def _interrupted(outputs: list[Path]) -> None:
    """Say, in one line, where the finished cells of an interrupted run are kept."""
    partials = [partial_path(output) for output in outputs if partial_path(output).exists()]
    kept = sum(int(cells_done(p).sum()) for p in partials)
    where = ", ".join(map(str, partials)) or "no file"
    print(f"gonio: interrupted; {kept} finished incident cells kept in {where} (rerun with --resume)", file=sys.stderr)


def sweep_points(raw: dict, varied: list[tuple[str, list]]) -> list[tuple[str, dict]]:
    """Every combination of the varied values: (name suffix, raw scene with them set)."""
    names = [key for key, _ in varied]
    points = []
    for values in itertools.product(*(v for _, v in varied)):
        point = copy.deepcopy(raw)
        for key, value in zip(names, values, strict=True):
            section, name = key.split(".")
            point.setdefault(section, {})[name] = value
        suffix = "_".join(f"{key}={_tag(v)}" for key, v in zip(names, values, strict=True))
        points.append((suffix, point))
    return points


def _tag(value) -> str:
    """A value as it reads in a file name."""
    text = ",".join(map(str, value)) if isinstance(value, list) else str(value)
    return re.sub(r"[^A-Za-z0-9.,+-]", "-", text)


def sweep(args) -> int:
    if args.scene is None:
        text, base_dir, stem = Scene.default_toml(), Path("."), "default"
    else:
        path = Path(args.scene)
        Scene.from_toml(path)  # one clear line if the file itself is bad
        text, base_dir, stem = path.read_text(encoding="utf-8"), path.parent, path.stem
    scenes, outputs = [], []
    for suffix, raw in sweep_points(tomllib.loads(text), args.vary):
        scene = Scene.from_dict(raw, base_dir=base_dir, source=f"{args.scene or '<built-in default scene>'} {suffix}")
        scenes.append(scene.replace(rays_per_cell=args.rays, threads=args.threads, seed=args.seed))
        outputs.append(args.output_dir / f"{stem}_{suffix}.h5")
    if not args.output_dir.is_dir():
        raise GonioError(f"--output-dir {str(args.output_dir)!r} is not a directory")
    finished = {}  # with --resume: points whose table is already complete are kept as they are
    if args.resume:
        for k, (scene, output) in enumerate(zip(scenes, outputs, strict=True)):
            if output.exists() and not partial_path(output).exists():
                table = BRDFTable.load(output)
                if not written_for(table, scene):
                    raise GonioError(f"{str(output)!r} was written for a different scene; resume needs the same sweep")
                finished[k] = table
    todo = [k for k in range(len(scenes)) if k not in finished]
    resume = [partial_path(outputs[k]).exists() for k in todo] if args.resume else False
    start = time.perf_counter()
    try:
        traced = simulate_many(
            [scenes[k] for k in todo],
            [outputs[k] for k in todo],
            not args.quiet,
            resume,
            args.overwrite,
            args.scheduler,
        )
    except KeyboardInterrupt as err:
        _interrupted(outputs)
        return exit_code(err)
    seconds = time.perf_counter() - start
    tables = [finished[k] if k in finished else traced[todo.index(k)] for k in range(len(scenes))]
    if args.report:
        from .sweep_report import sweep_html

        page = sweep_html(tables, [str(o) for o in outputs], [0] * len(tables), f"sweep of {stem}")
        page_path = args.output_dir / f"{stem}_sweep.html"
        write_atomically(page_path, page.encode("utf-8"), True)
    if args.quiet:  # warnings and errors alone
        return 0
    kept = f" ({len(finished)} finished before)" if finished else ""
    print(f"sweep of {len(tables)} scenes{kept} on {_executor(args.scheduler, scenes[0])}: {seconds:.2f} s")
    print(f"{'table':<48} {'albedo':>15}  {'rel.mc':>7}  {'rel.surf':>8}  {'rays':>12}  {'seconds':>8}")
    for table, output in zip(tables, outputs, strict=True):
        albedo = table.albedo()[table.stats["done"]][:, 0]
        surface = np.nanmax(table.relative_error(error="surface")) if table.has_surface_error else np.nan
        print(
            f"{output!s:<48} {albedo.min():7.4f}-{albedo.max():.4f}  {np.nanmax(table.relative_error()):7.2%}  "
            f"{'n/a' if np.isnan(surface) else f'{surface:.2%}':>8}  "
            f"{int(table.stats['rays'].sum()):12,}  {table.stats['seconds'].sum():8.2f}"
        )
    if args.report:
        print(f"wrote {page_path}")
    return 0
