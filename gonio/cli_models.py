"""Command line, the commands that show a table (against a model if asked): ``gonio plot | compare | fit | report``.

Their options are built in :func:`gonio.cli.build_parser`; no physics here
(:mod:`gonio.compare`, :mod:`gonio.fitting`).
"""

from __future__ import annotations

import time

import numpy as np

from . import compare as cmp
from . import fitting
from .errors import GonioError
from .summary import ERROR_NAMES, json_text, print_comparison, show_params
from .table import BRDFTable


def _model_params(args) -> dict:
    """Model parameters given on the command line, angles converted to radians."""
    params = {k.removeprefix("param_"): v for k, v in vars(args).items() if k.startswith("param_") and v is not None}
    return {k: (np.radians(v) if k in fitting.ANGLES else v) for k, v in params.items()}


def _figure_cell(table: BRDFTable, args) -> int:
    """The incident cell of the figure: ``--incident``, or the done cell nearest 30 deg."""
    done = cmp.done_cells(table)
    if args.incident is not None:
        return int(table.incident.cell_of(args.incident))
    return int(done[np.argmin(np.abs(table.incident.theta_center[done] - np.radians(30)))])


def _brdf_figure(table: BRDFTable, args, comparison, title: str, channel: int) -> None:
    """The table's figure (beside a model's, with ``comparison``) at the cell ``args`` names, to ``args.output``."""
    from .plot import brdf_figure, save  # matplotlib (~1 s to import) only for figures

    cell, light = _figure_cell(table, args), getattr(args, "light", 50.0)
    save(brdf_figure(table, cell, comparison, title=title, channel=channel, light=light), args.output)


def _channel(table: BRDFTable, text: str) -> int:
    """The channel named on the command line: an index, a name ("G") or a wavelength ("550")."""
    labels = [str(c) for c in table.channels]
    for k, label in enumerate(labels):
        if text == label or (table.channels.dtype.kind == "f" and _same_number(text, table.channels[k])):
            return k
    if text.isdigit() and int(text) < len(labels):
        return int(text)
    raise GonioError(f"--channel {text}: the table has channels {', '.join(labels)} (or give an index)")


def _same_number(text: str, value: float) -> bool:
    try:
        return float(text) == float(value)
    except ValueError:
        return False


def _theta_max(args):
    return None if args.theta_max is None else np.radians(args.theta_max)


def _compare(table: BRDFTable, model, args, channel: int):
    """The comparison the options of ``plot`` and ``compare`` ask for."""
    return cmp.compare(
        table,
        model,
        channel=channel,
        theta_max=_theta_max(args),
        threads=args.threads,
        grid=args.grid,
        error=args.error,
        order=getattr(args, "order", None),
    )


def _shown(args):
    """The table a figure or page shows, its channel, the comparison with ``--model`` or ``--table`` (or None),
    and what it is against, in words."""
    table = BRDFTable.load(args.table)
    channel = _channel(table, args.channel)
    comparison, against = None, None
    if getattr(args, "other", None) is not None:
        comparison, what = _against_table(table, args, channel)
        against = f"{args.other}: {what}"
    elif args.model is not None:
        params = fitting.resolve(args.model, _model_params(args))
        comparison = _compare(table, fitting.build(args.model, params), args, channel)
        against = f"{args.model}: {show_params(params)}"
    elif _model_params(args):
        raise GonioError("model parameters need --model")
    return table, channel, comparison, against


def _against_table(table: BRDFTable, args, channel: int):
    """``--table OTHER`` on ``table``'s cells: the comparison (both tables' errors where known), and what of it."""
    if args.model is not None or _model_params(args):
        raise GonioError("give --model or --table, not both")
    other, order = cmp.other_table(args.other, table), getattr(args, "order", None)
    if order is not None and not other.by_order:
        raise GonioError(
            f"--table {args.other} has no BRDF by order: --order compares tables simulated with "
            "[effects] brdf_by_order = true"
        )
    values, errors, what = cmp.other_channel(other if order is None else other.order(order), table, channel)
    c = cmp.compare(
        table,
        str(args.other),
        values=values,
        other_errors=errors,
        channel=channel,
        theta_max=_theta_max(args),
        error=args.error,
        order=order,
    )
    return c, what if order is None else f"{what}, order {order}"


def plot(args) -> int:
    table, channel, comparison, _ = _shown(args)
    _brdf_figure(table, args, comparison, str(args.table), channel)
    print(f"wrote {args.output}")
    return 0


def compare(args) -> int:
    if args.other is not None:
        return _compare_tables(args)
    if args.model is None:
        raise GonioError("compare needs --model (or --table)")
    table = BRDFTable.load(args.table)
    params = fitting.resolve(args.model, _model_params(args))
    model = fitting.build(args.model, params)
    began = time.perf_counter()
    channel = _channel(table, args.channel)
    c = _compare(table, model, args, channel)
    seconds = time.perf_counter() - began
    table = table if args.order is None else table.order(args.order)  # the figure and the books of that order
    if args.output:
        _brdf_figure(table, args, c, f"{args.table} vs {args.model}", channel)
    if args.json:
        print(json_text(c.to_dict() | {"seconds": seconds, "order": args.order}))
        return 0
    order = f"; against the table's scattering order {args.order} alone" if args.order else ""
    print(f"{args.model}: {show_params(params)}{order}")
    print_comparison(c, table, seconds)
    return 0


def fit(args) -> int:
    table = BRDFTable.load(args.table)
    family = fitting.ANISOTROPIC.get(args.model, args.model) if args.anisotropic else args.model
    if args.anisotropic and family == args.model:
        raise GonioError(f"--anisotropic applies to {', '.join(fitting.ANISOTROPIC)}, not to {args.model}")
    given = _model_params(args)
    values = fitting.resolve(family, given)
    unknown = [name for name in args.fix if name not in values]
    if unknown:
        raise GonioError(f"--fix {unknown[0]}: {family} takes {', '.join(values)}")
    fixed = {name: values[name] for name in args.fix}
    channel = _channel(table, args.channel)
    start = {k: v for k, v in given.items() if k not in fixed}
    result = fitting.fit(
        table,
        family,
        start=start,
        fixed=fixed,
        weight=args.weight,
        theta_max=_theta_max(args),
        threads=args.threads,
        grid=args.grid,
        channel=channel,
        error=args.error,
    )
    if args.output:
        _brdf_figure(table, args, result.comparison, f"{args.table}: fitted {family}", channel)
    if args.json:
        print(json_text(result.to_dict()))
        return 0
    print(f"{family}: {show_params(result.params, result.stderr)}")
    print(
        f"(+- statistical, from the table's {ERROR_NAMES[result.comparison.error]}; {result.nfev} evaluations, "
        f"{result.seconds:.1f} s, {result.message})"
    )
    print_comparison(result.comparison, table, result.seconds)
    return 0


def _compare_tables(args) -> int:
    """``compare A.h5 --table B``: B on A's cells, the same metrics as a model's, both tables' errors where known."""
    table = BRDFTable.load(args.table)
    channel = _channel(table, args.channel)
    began = time.perf_counter()
    c, what = _against_table(table, args, channel)
    seconds = time.perf_counter() - began
    table = table if args.order is None else table.order(args.order)
    if args.output:
        _brdf_figure(table, args, c, f"{args.table} vs {args.other}", channel)
    if args.json:
        print(json_text(c.to_dict() | {"seconds": seconds, "other": what, "order": args.order}))
        return 0
    print(f"{args.other}: {what}")
    print_comparison(c, table, seconds)
    return 0


def report(args) -> int:
    """``gonio report``: a table's page (:mod:`gonio.report`), against a model or table if named; or a sweep's."""
    from pathlib import Path

    from .files import beside, writable, write_atomically
    from .report import report_html

    if args.more:
        return _sweep_report([args.table, *args.more], args)
    output = Path(args.output) if args.output else beside(args.table, ".html")
    writable(output, args.overwrite, [args.table, args.other] if args.other else [args.table])  # before any work
    began = time.perf_counter()
    table, channel, comparison, against = _shown(args)
    page = report_html(table, str(args.table), comparison, channel, args.incident, against)
    write_atomically(output, page.encode("utf-8"), args.overwrite)
    print(f"wrote {output} ({len(page) / 2**20:.2f} MiB, {time.perf_counter() - began:.1f} s)")
    return 0


def _sweep_report(paths: list[str], args) -> int:
    """``gonio report A.h5 B.h5 ...``: one page over the tables (:mod:`gonio.sweep_report`)."""
    from .files import write_atomically
    from .sweep_report import sweep_html, sweep_output

    if args.model is not None or args.other is not None or _model_params(args):
        raise GonioError("a page over several tables takes no --model or --table: compare them one by one")
    output = sweep_output(paths, args.output, args.overwrite)  # before any work
    began = time.perf_counter()
    tables = [BRDFTable.load(p) for p in paths]
    page = sweep_html(tables, paths, [_channel(t, args.channel) for t in tables], f"sweep of {len(paths)} tables")
    write_atomically(output, page.encode("utf-8"), args.overwrite)
    print(f"wrote {output} ({len(page) / 2**20:.2f} MiB, {time.perf_counter() - began:.1f} s)")
    return 0
