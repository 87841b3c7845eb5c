"""``mfsmc-jax plot``: the figures of a sweep results folder and its HTML page."""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, cast

from mfsmc_jax.cli.options import output_dir
from mfsmc_jax.config import ConfigError
from mfsmc_jax.engine.folders import folder_kind
from mfsmc_jax.names import metric_label
from mfsmc_jax.runtime import enable_compilation_cache

if TYPE_CHECKING:
    import pandas as pd

PLOT_FORMATS = ("png", "pdf", "svg")
# The figure each other kind of folder has, drawn by the command that wrote it.
OWN_FIGURES = {
    "margin": "margins.png",
    "tune": "convergence.png",
    "falsify": "worst_flight.png",
    "simulate": "flight.png",
}
DEFAULT_PLOT_METRICS = ("rms_z", "rms_phi", "rms_theta", "rms_psi")


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "plot",
        help="draw stability maps, RMS maps and error distributions of a sweep",
        description="Draw the figures of a sweep results folder into DIR/figures: the fraction "
        "of seeds stable over two axes (one panel per controller, 50% contour), the median of "
        "each metric over the flights that did not diverge and its 95th percentile where every cell holds 20 "
        "flights or more, the metric's distribution per controller (violin and ECDF) and the "
        "flights' status by controller, and DIR/index.html, one page with every figure. Without --x/--y the "
        "first two grid axes of the sweep are used (one grid axis: controller on the other axis). "
        "--flights re-simulates flights with a trace (sweeps store none).",
    )
    p.add_argument("dir", metavar="DIR", help="results folder written by `mfsmc-jax sweep --out DIR`")
    p.add_argument(
        "--x",
        metavar="AXIS",
        help="column for the x axis: a sweep axis by its dotted path (delay.input), seed or controller",
    )
    p.add_argument("--y", metavar="AXIS", help="column for the y axis (as --x)")
    p.add_argument(
        "--controller",
        dest="controllers",
        action="extend",
        nargs="+",
        metavar="NAME",
        help="only these control laws, in this order (default: all)",
    )
    p.add_argument(
        "--metric",
        dest="metrics",
        action="extend",
        nargs="+",
        metavar="METRIC",
        help="metrics to map and plot (default: rms_z rms_phi rms_theta rms_psi)",
    )
    p.add_argument(
        "--flights",
        action="extend",
        nargs="+",
        metavar="LAW:ID",
        help="re-simulate these flights (e.g. pid:0 mfsmc_state:12) and draw their "
        "true, estimated and desired z, phi, theta, psi",
    )
    p.add_argument(
        "--format",
        dest="formats",
        action="extend",
        nargs="+",
        metavar="FMT",
        help="file formats, any of png pdf svg (default: png pdf)",
    )
    p.add_argument("--out", metavar="FOLDER", help="where to write (default: DIR/figures)")
    p.set_defaults(run=run)


def _plot_choice(option: str, value: str, allowed: Sequence[str], what: str) -> None:
    if value not in allowed:
        raise ConfigError(f"{option} {value!r}: not {what}; allowed: {', '.join(allowed) or '(none)'}")


def _plot_flights(items: Sequence[str], table: pd.DataFrame) -> list[tuple[str, int]]:
    out = []
    for item in items:
        law, sep, fid = item.partition(":")
        if not sep or not fid.isdigit() or not law:
            raise ConfigError(f"--flights {item!r}: allowed: LAW:ID, e.g. pid:3")
        ids = table.loc[table["controller"] == law, "flight"]
        laws = list(dict.fromkeys(table["controller"]))
        _plot_choice("--flights", law, laws, "a controller of this sweep")
        if int(fid) not in set(ids):
            raise ConfigError(
                f"--flights {item!r}: no flight {fid} of {law}; allowed: {ids.min()}..{ids.max()}"
            )
        out.append((law, int(fid)))
    return out


def _rows(table: pd.DataFrame, mask) -> pd.DataFrame:
    """``table[mask]``, typed as the DataFrame it is."""
    return cast("pd.DataFrame", table[mask])


def _fewest_per_cell(table: pd.DataFrame, x: str, y: str, controllers: Sequence[str]) -> int:
    """The fewest flights in a non-empty cell of a map, over the maps of every controller."""
    from mfsmc_jax import plotting

    tables = (
        [table] if "controller" in (x, y) else [_rows(table, table["controller"] == c) for c in controllers]
    )
    counts = [plotting.cell_counts(t, x, y).to_numpy() for t in tables if len(t)]
    filled = [c[c > 0] for c in counts if (c > 0).any()]
    return int(min(c.min() for c in filled)) if filled else 0


def _plot_run(args: argparse.Namespace, folder: Path, kind: str) -> int:
    """The figures of a finished estimate (``convergence``, ``failures``) or sensitivity run
    (``sobol``) folder, drawn again from its files into ``--out`` (default DIR/figures)."""
    import pandas as pd

    from mfsmc_jax import plotting as plots
    from mfsmc_jax.config.sweep import sweep_from_table
    from mfsmc_jax.engine import results
    from mfsmc_jax.plotting.common import Plot
    from mfsmc_jax.plotting.estimate import convergence_figure, failures_figure

    for option, value in (
        ("--x", args.x),
        ("--y", args.y),
        ("--controller", args.controllers),
        ("--flights", args.flights),
    ):
        if value:
            article = "an" if kind == "estimate" else "a"
            raise ConfigError(
                f"{option}: an option of a sweep folder's figures; {folder} is {article} {kind} folder"
            )
    manifest = results.load_manifest(folder)
    formats = list(dict.fromkeys(args.formats or ("png", "pdf")))
    for f in formats:
        _plot_choice("--format", f, PLOT_FORMATS, "a figure format")
    figures: list[tuple[Plot, str]] = []
    if kind == "estimate":
        if args.metrics:
            raise ConfigError(
                f"--metric: an option of sweep and sensitivity folders; {folder} is an estimate folder"
            )
        record = json.loads((folder / "estimate.json").read_text(encoding="utf-8"))
        flights = pd.read_parquet(folder / "flights.parquet")
        axes = sweep_from_table(manifest["config"], tuple(manifest.get("overrides", ()))).random
        title = f"{manifest.get('controller')}: P({manifest.get('event')}), {manifest.get('method')}"
        figures.append((convergence_figure(record.get("history", []), title), "convergence"))
        if len(flights):
            figures.append((failures_figure(flights, axes, title), "failures"))
    else:
        table = pd.read_parquet(folder / "sobol.parquet")
        have = list(dict.fromkeys(table["metric"]))
        metrics = list(dict.fromkeys(args.metrics or have))
        for m in metrics:
            _plot_choice("--metric", m, have, "a metric of this sensitivity run")
        title = (
            f"{manifest.get('controller')}: Sobol' indices, {manifest.get('n_flights')} flights "
            f"({manifest.get('rows')} rows), 95% bootstrap intervals"
        )
        figures.append((plots.sobol_bars(table, metrics, title), "sobol"))
    out = Path(args.out) if args.out else folder / "figures"
    output_dir(str(out))
    written = []
    for fig, name in figures:
        files = plots.save(fig, out / name, formats)
        written += files
        print(
            f"wrote {files[0].with_suffix('')}.{{{','.join(formats)}}}"
            if len(files) > 1
            else f"wrote {files[0]}"
        )
    print(f"{len(written)} figure files in {out} (the {kind} folder's figures)")
    return 0


def run(args: argparse.Namespace) -> int:
    from mfsmc_jax import plotting as plots  # matplotlib and pandas: only once the command runs
    from mfsmc_jax.engine import results
    from mfsmc_jax.engine.flights import flight_toml, trace_sweep_flights
    from mfsmc_jax.outputs import page

    folder = Path(args.dir)
    unfinished = results.unfinished_sweep(folder)
    if unfinished is not None:
        raise ConfigError(f"DIR {args.dir}: {unfinished}")
    kind = folder_kind(folder)
    if kind in OWN_FIGURES:
        raise ConfigError(
            f"DIR {args.dir} is {'an' if kind[0] in 'aeiou' else 'a'} {kind} folder: its figure "
            f"{OWN_FIGURES[kind]} is drawn by `mfsmc-jax {kind}`; allowed: a sweep, estimate or "
            "sensitivity folder"
        )
    if kind in ("estimate", "sensitivity"):
        return _plot_run(args, folder, kind)
    if not (folder / "results.parquet").is_file():
        raise ConfigError(
            f"DIR {args.dir!r}: no results.parquet there; allowed: a folder written by "
            "`mfsmc-jax sweep --out DIR` (after the sweep has finished)"
        )
    table = results.load_results(folder)
    manifest = results.load_manifest(folder) if (folder / "manifest.json").is_file() else {}
    laws = list(dict.fromkeys(table["controller"]))
    for name in args.controllers or []:
        _plot_choice("--controller", name, laws, "a controller of this sweep")
    controllers = list(dict.fromkeys(args.controllers)) if args.controllers else laws
    shown = _rows(table, table["controller"].isin(controllers))
    metrics = list(dict.fromkeys(args.metrics or DEFAULT_PLOT_METRICS))
    for m in metrics:
        _plot_choice("--metric", m, plots.metric_columns(table), "a metric column of the results")
    formats = list(dict.fromkeys(args.formats or ("png", "pdf")))
    for f in formats:
        _plot_choice("--format", f, PLOT_FORMATS, "a figure format")
    axes = plots.axis_columns(table)
    for option, value in (("--x", args.x), ("--y", args.y)):
        if value is not None:
            _plot_choice(option, value, axes, "an axis column of the results")
    grid = [a for a in manifest.get("config", {}).get("sweep", {}).get("grid", {}) if a in axes]
    x, y = args.x, args.y
    if x is None and y is None:
        x, y = (grid[0], grid[1]) if len(grid) >= 2 else ((grid[0], "controller") if grid else (None, None))
    elif x is None or y is None:
        x, y = (x or "controller"), (y or "controller")
    if x is not None and x == y:
        raise ConfigError(f"--y {y!r}: must differ from --x; allowed: {', '.join(a for a in axes if a != x)}")
    pair = (x, y) if x is not None and y is not None else None  # the two axes of the maps, if any
    flights = _plot_flights(args.flights or [], table)
    out = Path(args.out) if args.out else folder / "figures"
    output_dir(str(out))

    written: list[Path] = []

    def save(fig, name: str) -> None:
        files = plots.save(fig, out / name.replace(".", "-"), formats)
        written.extend(files)
        what = files[0] if len(files) == 1 else f"{files[0].with_suffix('')}.{{{','.join(formats)}}}"
        print(f"wrote {what}")

    seeds = manifest.get("config", {}).get("sweep", {}).get("seeds")
    per_point = f", {seeds} seeds per grid point" if seeds else ""
    about = f"{len(shown)} flights of {', '.join(controllers)}{per_point}"

    def title(what: str) -> str:
        return f"{folder.name}: {what}\n{about}"

    save(plots.status_bars(shown, "controller", title=title("status by controller")), "status")
    if pair:
        x, y = pair
        save(plots.stability_map(table, x, y, controllers, title=title("stability")), f"stability_{x}_{y}")
    fewest = _fewest_per_cell(shown, *pair, controllers) if pair else 0
    if pair and fewest < plots.P95_MIN_FLIGHTS:
        print(
            f"note: no p95 maps: a cell holds as few as {fewest} flights (a 95th percentile needs "
            f"{plots.P95_MIN_FLIGHTS}; with fewer it is the largest one); more seeds give them"
        )
    for m in metrics:
        if pair:
            x, y = pair
            stats = ("median", "p95") if fewest >= plots.P95_MIN_FLIGHTS else ("median",)
            for stat in stats:
                save(
                    plots.rms_map(
                        table, x, y, m, stat, controllers, title=title(f"{stat} {metric_label(m)} per cell")
                    ),
                    f"{m}_{stat}_{x}_{y}",
                )
        for kind in ("violin", "ecdf"):
            save(plots.rms_distribution(shown, m, "controller", kind, title=title(kind)), f"{m}_{kind}")
    if flights:
        enable_compilation_cache()
        traces = trace_sweep_flights(folder, flights)
        fig = plots.flight_figure(traces, title=f"re-simulated flights of {folder.name}")
        save(fig, "flights_" + "_".join(f"{law}-{fid}" for law, fid in flights))
        for law, fid in flights:  # each flight as a scenario that re-flies it
            toml = out / f"flight-{law}-{fid}.toml"
            toml.write_text(flight_toml(folder, law, fid), encoding="utf-8")
            print(f"wrote {toml} (mfsmc-jax simulate {toml} re-flies it)")
    pngs = [f for f in written if f.suffix == ".png"]
    index = out.parent / "index.html" if out == folder / "figures" else out / "index.html"
    page.write_index(folder, shown, manifest, page.figure_entries(folder, manifest, pngs), out=index)
    print(f"wrote {index} (open it in a browser: every figure with what it shows)")
    print(f"{len(written)} figure files in {out}")
    return 0
