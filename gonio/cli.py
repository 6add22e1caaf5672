"""Command line (DESIGN §9): the parser, ``gonio info | lookup | surface | export``, and main.

The commands that trace (``simulate | sweep | plan``) are in :mod:`gonio.cli_runs`;
those that set a table against models (``plot | compare | fit``) in :mod:`gonio.cli_models`.

No physics here.

Exit codes: 0 success, 2 bad input (one line on stderr, no traceback),
1 internal error, 3 a file could not be stored (no space, file too large,
quota, I/O error) or every Dask worker was lost, 130 / 143 interrupted by
Ctrl-C / SIGTERM (finished cells kept for ``--resume``).
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import sys
import threading
import tomllib
import warnings
from pathlib import Path

import numpy as np

from . import cli_models as models_commands
from . import cli_runs as runs_commands
from . import compare as cmp
from . import fitting
from .cli_runs import sweep_points as sweep_points
from .errors import GonioError, GonioWarning, Interrupted, StorageError
from .export import FORMATS, export
from .heightfield import BOUNDARIES, Heightfield
from .klems_xml import SIDES
from .mesh import build_tile
from .plan import check_memory
from .readers import IMAGE_SUFFIXES
from .scene import Scene
from .summary import json_text, print_surface, table_info
from .surface import analyse
from .table import INTERPOLATIONS, BRDFTable, gonio_version
from .vec import spherical


class _Parser(argparse.ArgumentParser):
    """argparse that reports bad usage as one line, exit code 2."""

    def error(self, message):
        raise GonioError(f"{message} (see '{self.prog} --help')")


def _direction(text: str) -> np.ndarray:
    try:
        theta, phi = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not THETA,PHI in degrees") from None
    if not (0 <= theta <= 90 and np.isfinite(phi)):
        raise argparse.ArgumentTypeError(f"{text!r}: theta must be in [0, 90] degrees")
    return spherical(np.radians(theta), np.radians(phi))


FIGURE_SUFFIXES = (".png", ".pdf", ".svg")


def _figure_file(text: str) -> Path:
    path = Path(text)
    if path.suffix.lower() not in FIGURE_SUFFIXES:
        raise argparse.ArgumentTypeError(f"{text!r}: a figure file must end in {', '.join(FIGURE_SUFFIXES)}")
    if not path.parent.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r}: directory {str(path.parent)!r} does not exist")
    return path


SCHEDULER_HELP = "trace on Dask: local:N (a local cluster of N processes) or tcp://HOST:PORT (needs gonio[dask])"


def _vary(text: str) -> tuple[str, list]:
    """``SECTION.KEY=V1,V2,...`` -> (``SECTION.KEY``, values); values are TOML, bare words are strings."""
    key, sep, values = text.partition("=")
    if not sep or not re.fullmatch(r"[a-z_]+\.[a-z_]+", key.strip()) or not values.strip():
        raise argparse.ArgumentTypeError(f"{text!r}: must be SECTION.KEY=V1,V2,... (e.g. surface.alpha=0.1,0.2,0.4)")
    try:
        parsed = tomllib.loads(f"v = [{values}]")["v"]
    except tomllib.TOMLDecodeError:  # bare words: effects.material=Au,Ag
        parsed = [v.strip() for v in values.split(",")]
    if len(parsed) == 0 or any(v == "" for v in parsed):
        raise argparse.ArgumentTypeError(f"{text!r}: give at least one value, separated by commas")
    return key.strip(), parsed


def _argument(parse, what: str, ok, must: str):
    """An argparse type: ``parse(text)`` if ``ok`` accepts it, else one line saying what it must be."""

    def check(text: str):
        try:
            value = parse(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {what}") from None
        if not ok(value):
            raise argparse.ArgumentTypeError(f"{text!r}{must}")
        return value

    return check


_positive_int = _argument(int, "an integer", lambda v: v > 0, " must be positive")
_non_negative_int = _argument(int, "an integer", lambda v: v >= 0, " must not be negative")
_positive_float = _argument(float, "a number", lambda v: np.isfinite(v) and v > 0, " must be a positive number")
_light_angle = _argument(  # a light's angle from the view in degrees
    float, "a number", lambda v: 0 <= v < 90, ": the light must be 0 to 90 deg (not included) from the view"
)


def _run_arguments(p: argparse.ArgumentParser, outputs: str, interrupted: str) -> None:
    """The options of a command that traces: overrides of the scene, files, executor."""
    p.add_argument("--rays", type=_non_negative_int, help="rays per incident cell (overrides the scene)")
    p.add_argument("--threads", type=_non_negative_int, help="worker threads, 0 = all cores (overrides the scene)")
    p.add_argument("--seed", type=_non_negative_int, help="random seed of the rays (overrides the scene)")
    p.add_argument("--overwrite", action="store_true", help=f"replace {outputs}")
    p.add_argument("--resume", action="store_true", help=f"continue {interrupted}")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no summary: warnings and errors alone")
    p.add_argument("--scheduler", help=SCHEDULER_HELP)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="gonio", description="A virtual gonioreflectometer: BRDF tables from microgeometry.")
    parser.add_argument("--version", action="version", version=f"gonio {gonio_version()}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("simulate", help="trace a scene and write its BRDF table")
    p.add_argument("scene", nargs="?", help="scene TOML file (default: the built-in default scene)")
    p.add_argument("-o", "--output", help="output HDF5 file (default: outputs/<scene name>.h5)")
    _run_arguments(p, "an existing output", "an interrupted run of the same scene")
    p.add_argument("--json", action="store_true", help="the summary as JSON on stdout (what gonio info --json says)")
    p.add_argument("--report", action="store_true", help="write the table's HTML page beside it (gonio report)")

    p = sub.add_parser("sweep", help="one table per value of scene keys, over one executor")
    p.add_argument("scene", nargs="?", help="scene TOML file (default: the built-in default scene)")
    p.add_argument(
        "--vary",
        action="append",
        required=True,
        type=_vary,
        metavar="SECTION.KEY=V1,V2,...",
        help="scene key and its values (TOML); repeat for a grid of every combination",
    )
    p.add_argument("-o", "--output-dir", type=Path, default=Path("outputs"), help="directory of the tables")
    _run_arguments(p, "existing tables", "an interrupted sweep of the same scenes")
    p.add_argument("--report", action="store_true", help="write one HTML page over the sweep in the directory")

    p = sub.add_parser("plan", help="what a scene will run and cost, before anything is traced")
    p.add_argument("scene", nargs="?", help="scene TOML file (default: the built-in default scene)")
    p.add_argument("--rays", type=_non_negative_int, help="rays per incident cell (overrides the scene)")
    p.add_argument("--threads", type=_non_negative_int, help="worker threads, 0 = all cores (overrides the scene)")
    p.add_argument("--no-calibrate", action="store_true", help="skip the timing run (no time estimate)")
    p.add_argument("--json", action="store_true", help="machine-readable output")

    p = sub.add_parser("info", help="describe a BRDF table")
    p.add_argument("table", help="HDF5 table written by gonio")
    p.add_argument("--json", action="store_true", help="machine-readable output")

    p = sub.add_parser("surface", help="microfacet statistics of a surface: stats, or a figure with show")
    surface = p.add_subparsers(dest="surface_command", required=True, parser_class=_Parser)
    for name, text in (
        ("stats", "height and slope statistics, measured D and G1 against Beckmann, GGX and Smith"),
        ("show", "a figure: height map, slope histogram, measured D and G1 next to the models"),
    ):
        q = surface.add_parser(name, help=text)
        q.add_argument("surface", help="scene TOML, grey-scale bump-map image, or height file (.npy .npz .h5 text)")
        q.add_argument("--pixel-size", type=_positive_float, help="image/file: sample spacing (default: longer side 1)")
        q.add_argument("--height-scale", type=float, help="image/file: height of full white, or factor on the heights")
        q.add_argument("--dataset", help="file: name of the array in a .npz or .h5 file")
        q.add_argument("--boundary", choices=BOUNDARIES, help="image/file: periodic (default), mirror or finite")
        q.add_argument("--rays", type=_non_negative_int, default=20_000, help="rays per direction for G1; 0 skips it")
        q.add_argument("--threads", type=_non_negative_int, default=0, help="threads for G1, 0 = all cores")
        if name == "stats":
            q.add_argument("--json", action="store_true", help="machine-readable output")
        else:
            q.add_argument("-o", "--output", type=_figure_file, required=True, help="figure file (.png, .pdf, .svg)")

    p = sub.add_parser("lookup", help="evaluate a BRDF table at one pair of directions")
    p.add_argument("table", help="HDF5 table written by gonio")
    p.add_argument("--wi", type=_direction, required=True, metavar="THETA,PHI", help="toward the light, degrees")
    p.add_argument("--wo", type=_direction, required=True, metavar="THETA,PHI", help="toward the viewer, degrees")
    p.add_argument(
        "--interpolation",
        choices=INTERPOLATIONS,
        default=None,
        help="nearest: the cells' value; linear: continuous, keeping each cell's average (on the rgl layout: the "
        "RGL readers' reconstruction, errors carried through it); linear-outgoing: continuous in wo, the incident "
        "cell's albedo (errors: the cells'). Default: the table's own (rgl: linear; others: nearest)",
    )
    p.add_argument("--json", action="store_true", help="machine-readable output")

    p = sub.add_parser("export", help="write a BRDF table in a format renderers and lighting tools read")
    p.add_argument("table", help="HDF5 table written by gonio")
    p.add_argument(
        "--format",
        required=True,
        choices=sorted(FORMATS),
        help="klems: WINDOW/Radiance BSDF XML; merl: MERL binary (isotropic); rgl: RGL .bsdf (Mitsuba 3)",
    )
    p.add_argument("-o", "--output", required=True, help="file to write")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output")
    p.add_argument(
        "--side",
        choices=sorted(SIDES),
        help="klems: the side the surface is seen from; interior (the default): from +z, Radiance's front, where "
        "a floor's or a window's normal points (the room); exterior: from -z, a facade seen from outside",
    )

    for name, text in (
        ("report", "one self-contained HTML page of a table: scene, energy, lobes, accuracy, cost (and a model)"),
        ("plot", "figure of one incident cell: hemisphere, slices, lobe, albedo (and a model if given)"),
        ("compare", "an analytic model against a table, projected onto its cells"),
        ("fit", "least-squares fit of a model family to a table"),
    ):
        p = sub.add_parser(name, help=text)
        p.add_argument("table", help="HDF5 table written by gonio")
        p.add_argument("--model", required=name == "fit", choices=list(fitting.FAMILIES), help="model family")
        if name == "report":
            p.add_argument(
                "--incident",
                type=_direction,
                action="append",
                metavar="THETA,PHI",
                help="an incident direction whose lobes to show; repeatable (default: all of a small table, else "
                "the cells nearest 0, 30, 60 and 80 deg)",
            )
        else:
            p.add_argument("--incident", type=_direction, metavar="THETA,PHI", help="incident direction of the figure")
        p.add_argument("--theta-max", type=_positive_float, metavar="DEG", help="leave out cells beyond this theta")
        p.add_argument("--threads", type=_non_negative_int, default=0, help="threads, 0 = all cores")
        p.add_argument("--channel", default="0", help="channel of the table: its index, name or wavelength (default 0)")
        p.add_argument(
            "--error",
            choices=("mc", "surface"),
            help="the table's error for chi2, z and fitted errors: surface (the material; default where the table "
            "has it) or mc (Monte Carlo: this surface)",
        )
        p.add_argument(
            "--grid",
            type=_positive_int,
            help="project on a fixed midpoint grid as fine as a GRID x GRID Shirley-Chiu partition "
            f"(e.g. {cmp.GRID}) instead of converging each cell average to 1e-3",
        )
        if name == "compare":
            p.add_argument(
                "--order",
                type=int,
                choices=(1, 2, 3),
                help="the table's scattering order alone (3: three bounces and more; a table simulated with "
                "[effects] brdf_by_order = true), against the model or the same order of --table",
            )
        group = p.add_argument_group("model parameters (angles in degrees)")
        for param in sorted({q for f in fitting.FAMILIES.values() for q in f.parameters}):
            group.add_argument(f"--{param.replace('_', '-')}", dest=f"param_{param}", type=float, metavar="X")
        if name == "plot":
            p.add_argument("-o", "--output", type=_figure_file, required=True, help="figure file (.png, .pdf, .svg)")
            p.add_argument(
                "--light",
                type=_light_angle,
                default=50.0,
                metavar="DEG",
                help="the sphere's light, degrees from the view (0 to 89; default 50)",
            )
            continue
        if name in ("report", "compare"):
            p.add_argument(
                "--table",
                dest="other",
                metavar="OTHER",
                help="another table instead of a model: gonio's .h5, Klems XML (.xml) or MERL (.binary)",
            )
        if name == "report":
            p.add_argument(
                "more",
                nargs="*",
                metavar="TABLE",
                help="more tables (a sweep): one page over all of them, against the keys their scenes differ in",
            )
            p.add_argument(
                "-o",
                "--output",
                help="HTML file (default: TABLE.html beside the table; for several, <stem>_sweep.html)",
            )
            p.add_argument("--overwrite", action="store_true", help="replace an existing output")
            continue
        p.add_argument("-o", "--output", type=_figure_file, help="figure file (.png, .pdf, .svg)")
        p.add_argument("--json", action="store_true", help="machine-readable output")
        if name == "fit":
            p.add_argument("--anisotropic", action="store_true", help="fit the anisotropic form (beckmann, ggx, ward)")
            p.add_argument(
                "--fix",
                action="append",
                default=[],
                metavar="NAME",
                help="hold a parameter at its given (or default) value; repeatable. Given values start the others",
            )
            p.add_argument(
                "--weight", choices=("projected", "stderr"), default="projected", help="least-squares weights"
            )
    return parser


def _load_surface(args) -> tuple[Heightfield, str]:
    """The heightfield named on the command line, and a one-line description of it."""
    path = Path(args.surface)
    options = {
        "pixel_size": args.pixel_size,
        "height_scale": args.height_scale,
        "dataset": args.dataset,
        "boundary": args.boundary,
    }
    given = {k: v for k, v in options.items() if v is not None}
    if path.suffix.lower() == ".toml":
        if given:
            raise GonioError(
                f"--{next(iter(given)).replace('_', '-')} applies to image and height files; "
                "a scene file sets its [surface] keys itself"
            )
        scene = Scene.from_toml(path)
        check_memory(scene)
        return scene.heightfield(), f"{path} ({scene.surface['generator']})"
    if path.suffix.lower() in IMAGE_SUFFIXES:
        if "dataset" in given:
            raise GonioError("--dataset applies to .npz and .h5 files, not to images")
        return Heightfield.from_image(path, **given), f"{path} (image)"
    return Heightfield.from_file(path, **given), f"{path} (height file)"


def _cmd_surface(args) -> int:
    hf, what = _load_surface(args)
    tile = build_tile(hf)
    report = analyse(hf, rays=args.rays, threads=args.threads, tile=tile)
    if args.surface_command == "show":
        from .plot import save, surface_figure  # matplotlib (~1 s to import) only for figures

        fig = surface_figure(hf, tile, report, what)
        save(fig, args.output)
        print(f"wrote {args.output}")
        return 0
    if args.json:
        print(json_text({"surface": what, **report.to_dict()}, indent=2))
        return 0
    print_surface(report, what)
    return 0


def _cmd_info(args) -> int:
    info = table_info(BRDFTable.load(args.table))
    if args.json:
        print(json_text(info, indent=2))
        return 0
    for key, value in info.items():
        if key == "scene":
            print("scene:\n  " + value.strip().replace("\n", "\n  "))
        else:
            print(f"{key}: {value}")
    return 0


def _cmd_lookup(args) -> int:
    table = BRDFTable.load(args.table)
    how = table._interpolation(args.interpolation)
    i, j = (int(k) for k in table.cells_at(args.wi, args.wo))
    if not table.stats["done"][i]:
        done = int(table.stats["done"].sum())
        why = "an interrupted run: resume it" if not table.complete else "outside the run's [incident] theta"
        raise GonioError(
            f"incident cell {i} (theta {np.degrees(table.incident.theta_center[i]):.1f}, phi "
            f"{np.degrees(table.incident.phi_center[i]):.1f} deg) is not in the table, which holds {done} of "
            f"{table.incident.n} incident cells ({why})"
        )
    f, s = table.eval(args.wi, args.wo, how), table.stderr_at(args.wi, args.wo, interpolation=how)
    surface = table.stderr_at(args.wi, args.wo, "surface", how) if table.has_surface_error else np.full_like(s, np.nan)
    if args.json:
        print(
            json_text(
                {
                    "incident_cell": i,
                    "outgoing_cell": j,
                    "interpolation": how,
                    "channels": [str(c) for c in table.channels],
                    "brdf": f.tolist(),
                    "stderr": s.tolist(),
                    "stderr_surface": surface.tolist(),
                    "units": "1/sr",
                }
            )
        )
        return 0
    for c, name in enumerate(table.channels):
        of_surface = f", +- {surface[c]:.2g} of the material" if np.isfinite(surface[c]) else ""
        print(
            f"f_r[{name}] = {f[c]:.6g} 1/sr, +- {s[c]:.2g} Monte Carlo{of_surface}  "
            f"(incident cell {i}, outgoing cell {j})"
        )
    return 0


def _cmd_export(args) -> int:
    table = BRDFTable.load(args.table)
    done = export(table, args.output, args.format, overwrite=args.overwrite, inputs=[args.table], side=args.side)
    print(f"wrote {done.path} ({done.format}, from {table.incident.n} x {table.outgoing.n} cells)")
    for note in done.notes:
        print(f"  {note}")
    return 0


def _terminate(signum, frame):
    raise Interrupted(signum)


def main(argv: list[str] | None = None) -> int:
    """The command line: exit codes 0, 1 (internal error), 2 (bad input), 3 (a file could not be stored: no
    space, quota, file too large, I/O error), 128 + signal (interrupted)."""
    if threading.current_thread() is not threading.main_thread():
        return _main(argv)
    previous = signal.signal(signal.SIGTERM, _terminate)  # like Ctrl-C (a run sets its own handler while it traces)
    hook, sys.unraisablehook = sys.unraisablehook, _quiet_h5py(sys.unraisablehook)
    try:
        return _main(argv)
    finally:
        signal.signal(signal.SIGTERM, previous)
        sys.unraisablehook = hook


def _quiet_h5py(hook):
    """An unraisable-exception hook that drops h5py's complaints on freeing objects of a file whose writes
    failed (said already, as one line), and passes on anything else."""

    def quiet(unraisable):
        if "h5py" in repr(unraisable.object) or "h5py" in str(getattr(unraisable, "err_msg", "")):
            return
        hook(unraisable)

    return quiet


def _main(argv: list[str] | None) -> int:
    try:
        args = build_parser().parse_args(argv)
        commands = {
            "simulate": runs_commands.simulate_command,
            "sweep": runs_commands.sweep,
            "plan": runs_commands.plan,
            "info": _cmd_info,
            "lookup": _cmd_lookup,
            "export": _cmd_export,
            "surface": _cmd_surface,
            "plot": models_commands.plot,
            "report": models_commands.report,
            "compare": models_commands.compare,
            "fit": models_commands.fit,
        }
        with warnings.catch_warnings():
            warnings.simplefilter("always", GonioWarning)
            warnings.showwarning = _show_warning
            return commands[args.command](args)
    except GonioError as err:
        print(f"gonio: error: {err}", file=sys.stderr)
        return 2
    except StorageError as err:
        print(f"gonio: error: {err}", file=sys.stderr)
        return 3
    except KeyboardInterrupt as err:
        print("gonio: interrupted", file=sys.stderr)
        return runs_commands.exit_code(err)
    except MemoryError as err:  # what the estimate before allocating did not foresee (a huge image, say)
        print(f"gonio: error: out of memory ({err or 'allocation failed'}); try a smaller scene", file=sys.stderr)
        return 2
    except BrokenPipeError:  # output piped into `head` and the like
        sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - keep the interpreter's final flush quiet
        return 0


def _show_warning(message, category, filename, lineno, file=None, line=None):
    """Warnings as one line on stderr, without the source location."""
    print(f"gonio: warning: {message}", file=sys.stderr)


def entry_point() -> None:
    sys.exit(main())
