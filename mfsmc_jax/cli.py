"""Command line interface: ``mfsmc-jax simulate [CONFIG.toml] [--set key=value ...] ...``.

Parse, validate, build, run. Each subcommand is registered by an ``_add_<name>`` function that
sets its ``run`` callable; the scenario arguments (CONFIG, ``--controller``, ``--set``) are a
shared parent parser, so later subcommands (``sweep``, ``plot``, ``report``) take them the same
way. User mistakes (a :class:`~mfsmc_jax.config.ConfigError`, bad arguments) print
``error: <message>`` on stderr and exit with status 2, without a traceback.

This module imports JAX, pandas and matplotlib only inside the commands. The CLI turns on JAX's
persistent compilation cache (:func:`enable_compilation_cache`), so running the same static
configuration again does not recompile.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, cast

from mfsmc_jax.config import ConfigError, load_scenario, scenario_dict, validate_value
from mfsmc_jax.engine.flights import DEFAULT_TRACE_EVERY, run_flight
from mfsmc_jax.names import CHANNELS, DOFS, metric_unit
from mfsmc_jax.runtime import enable_compilation_cache, versions

if TYPE_CHECKING:
    import pandas as pd

    from mfsmc_jax.params import Params, SimConfig

EXIT_USAGE = 2
MAX_SEED = 2**32 - 1  # jax.random.key keeps 32 bits of the seed without x64

# The printed table: blocks of rows under a header of four columns. Each row is a family of
# FlightMetrics fields, ``<prefix>_<column>``; a family not listed here joins the first block
# whose columns it has, labelled by its prefix; rows whose values are all NaN (the boundary
# layers of PID) are left out. Single values follow, with the labels of SCALAR_LABELS.
TABLE_BLOCKS: tuple[tuple[tuple[str, ...], tuple[str, ...], dict[str, str]], ...] = (
    (
        DOFS,
        ("z [m]", "phi [rad]", "theta [rad]", "psi [rad]"),
        {
            "rms": "RMS error (true)",
            "rms_est": "RMS error (estimated)",
            "max": "max |error| (true)",
            "final": "final error (true)",
        },
    ),
    (
        CHANNELS,
        ("U1 [N]", "U2 [N m]", "U3 [N m]", "U4 [N m]"),
        {
            "effort": "RMS effort",
            "chatter": "chattering [per s]",
        },
    ),
    (
        DOFS,
        DOFS,
        {  # units as defined in mfsmc_jax.flight.metrics
            "osc": "oscillation index",
            "bl_width": "boundary layer (mean)",
            "in_layer": "fraction in layer",
        },
    ),
)
SCALAR_LABELS = {"sat_frac": "saturated fraction", "t_fail": "t_fail [s]"}
LABEL_WIDTH = 24
CELL_WIDTH = 12


class UsageError(Exception):
    """A bad command line (unknown option, missing value ...)."""


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser that raises instead of printing usage and exiting."""

    def error(self, message: str):
        raise UsageError(f"{self.prog}: {message}")


def _seed(text: str) -> int:
    value = int(text) if text.lstrip("-").isdigit() else -1
    if not 0 <= value <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"{text!r}: allowed: an integer in [0, {MAX_SEED}]")
    return value


def _positive_int(text: str) -> int:
    value = int(text) if text.isdigit() else 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: allowed: an integer >= 1")
    return value


# --------------------------------------------------------------------------------------------
# Scenario arguments, shared by the subcommands


def _scenario_arguments() -> argparse.ArgumentParser:
    parent = _Parser(add_help=False)
    parent.add_argument(
        "config",
        nargs="?",
        metavar="CONFIG.toml",
        help="scenario file (default: the package defaults, as in sweeps/default.toml)",
    )
    parent.add_argument(
        "--controller", metavar="NAME", help="control law; overrides the scenario's controller"
    )
    parent.add_argument(
        "--set",
        dest="overrides",
        action="extend",
        nargs="+",
        default=[],
        metavar="KEY=VALUE",
        help="override a setting or parameter by dotted key, e.g. --set delay.input=0.005 "
        "duration=5 (values are TOML; repeatable)",
    )
    return parent


def scenario_from_args(args: argparse.Namespace) -> tuple[Params, SimConfig]:
    """The validated scenario of the CONFIG, ``--set`` and ``--controller`` arguments."""
    params, config = load_scenario(args.config, args.overrides)
    if args.controller is not None:
        try:
            name = validate_value("controller", args.controller)
        except ConfigError as e:
            raise ConfigError(f"--{e}") from None
        config = dataclasses.replace(config, controller=name)
    return params, config


# --------------------------------------------------------------------------------------------
# One flight


def metric_rows(names: Sequence[str]) -> list[tuple[tuple[str, ...], list[tuple[str, tuple]]]]:
    """The table layout for these metric names: ``[(header, [(label, fields), ...]), ...]``."""
    placed: set[str] = set()

    def family(prefix: str, columns: tuple[str, ...]) -> tuple[str, ...] | None:
        fields = tuple(f"{prefix}_{c}" for c in columns)
        if all(f in names and f not in placed for f in fields):
            placed.update(fields)
            return fields
        return None

    blocks = []
    for columns, header, labels in TABLE_BLOCKS:
        rows = [(label, f) for prefix, label in labels.items() if (f := family(prefix, columns))]
        blocks.append((header, rows))
    for name in names:  # families this table does not know yet
        prefix, _, column = name.rpartition("_")
        for (columns, _, _), (_, rows) in zip(TABLE_BLOCKS, blocks):
            if column in columns and (fields := family(prefix, columns)):
                rows.append((prefix, fields))
                break
    scalars = [(SCALAR_LABELS.get(n, n), (n,)) for n in names if n not in placed]
    return blocks + [((), scalars)]


def _cell(value: float | bool) -> str:
    if isinstance(value, bool):
        return f"{'yes' if value else 'no':>{CELL_WIDTH}}"
    if not math.isfinite(value):
        return f"{'-':>{CELL_WIDTH}}"
    return f"{value:>{CELL_WIDTH}.6g}"


def format_metrics(metrics: dict[str, float | bool]) -> str:
    """The metrics of one flight as a table; non-finite values (t_fail of a stable flight) as -."""
    lines = []
    for header, rows in metric_rows(list(metrics)):
        rows = [(l, f) for l, f in rows if not all(_is_nan(metrics[n]) for n in f)]
        if not rows:
            continue
        if header:
            lines.append(" " * LABEL_WIDTH + "".join(f"{h:>{CELL_WIDTH}}" for h in header))
        for label, fields in rows:
            lines.append(f"{label:<{LABEL_WIDTH}}" + "".join(_cell(metrics[n]) for n in fields))
    return "\n".join(lines)


def format_compare(flights: dict[str, dict[str, float | bool]]) -> str:
    """Several flights' metrics side by side: one row per metric, labelled with its unit, one
    column per flight; rows that are NaN for every flight are left out, and a non-finite value
    (t_fail of a flight that did not diverge) shows as -, as in :func:`format_metrics`."""
    names = list(next(iter(flights.values())))
    rows = [n for n in names if not all(_is_nan(m[n]) for m in flights.values())]
    labels = {n: f"{n} [{u}]" if (u := metric_unit(n)) else n for n in rows}
    width = max(LABEL_WIDTH, *(len(v) + 2 for v in labels.values()))
    cell = max(CELL_WIDTH, *(len(law) + 2 for law in flights))
    lines = [" " * width + "".join(f"{law:>{cell}}" for law in flights)]
    for n in rows:
        lines.append(f"{labels[n]:<{width}}" + "".join(_cell(m[n]).rjust(cell) for m in flights.values()))
    return "\n".join(lines)


def _is_nan(value: float | bool) -> bool:
    return isinstance(value, float) and math.isnan(value)


# --------------------------------------------------------------------------------------------
# Environment and outputs


def _output_dir(text: str) -> Path:
    folder = Path(text)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ConfigError(f"--out {text}: cannot create the folder ({e.strerror})") from None
    if not os.access(folder, os.W_OK):
        raise ConfigError(f"--out {text}: the folder is not writable")
    return folder


# --------------------------------------------------------------------------------------------
# simulate


def _add_simulate(subparsers, scenario: argparse.ArgumentParser) -> None:
    p = subparsers.add_parser(
        "simulate",
        parents=[scenario],
        help="run one flight; write metrics, trace and figure",
        description="Run one closed-loop flight and write DIR/metrics.json, DIR/trace.parquet "
        "and DIR/flight.png. Non-finite numbers in metrics.json are null (t_fail: no "
        "divergence; metrics.eval_end: end of flight).",
    )
    p.add_argument(
        "--out", default="out/simulate", metavar="DIR", help="output folder (default: out/simulate)"
    )
    p.add_argument("--seed", type=_seed, default=0, help="seed of the sensor noise (default 0)")
    p.add_argument(
        "--trace-every",
        type=_positive_int,
        default=DEFAULT_TRACE_EVERY,
        metavar="N",
        help="record every N-th control tick (default 4: 100 Hz at 400 Hz)",
    )
    p.add_argument(
        "--compare",
        metavar="LAW,LAW,...",
        help="fly several control laws on the same noise and overlay them, e.g. "
        "--compare pid,mfsmc_input,mfsmc_state (as the paper's Fig. 1)",
    )
    p.set_defaults(run=cmd_simulate)


def _compare_laws(text: str | None) -> list[str]:
    if text is None:
        return []
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise ConfigError(f"--compare {text!r}: expected a comma-separated list of control laws")
    for n in names:
        try:
            validate_value("controller", n)
        except ConfigError as e:
            raise ConfigError(f"--compare: {e}") from None
    if len(set(names)) != len(names):
        raise ConfigError(f"--compare {text}: each control law once")
    return names


def cmd_simulate(args: argparse.Namespace) -> int:
    params, config = scenario_from_args(args)
    if args.trace_every > config.n_ticks:
        raise ConfigError(
            f"--trace-every {args.trace_every}: more than the flight's {config.n_ticks} ticks; "
            f"allowed: 1..{config.n_ticks}"
        )
    laws = _compare_laws(args.compare)
    out = _output_dir(args.out)
    cache = enable_compilation_cache()
    if laws:
        return _simulate_compare(args, params, config, laws, out, cache)

    _announce_compile([config.controller], cache)
    start = time.perf_counter()
    flight = run_flight(params, config, args.seed, args.trace_every)
    wall = time.perf_counter() - start

    from mfsmc_jax.plotting.flights import flight_figure

    source = args.config or "package defaults"
    print(
        f"controller {config.controller} | {config.duration:g} s at {config.control_rate:g} Hz "
        f"({config.n_ticks} ticks) | seed {args.seed} | {source}"
        + (f" with {len(args.overrides)} override(s)" if args.overrides else "")
    )
    cache_note = f"compile cache {cache}" if cache else "compile cache off"
    print(f"simulated in {wall:.2f} s wall, compile included ({cache_note})\n")
    print(format_metrics(flight.metrics))

    record = {
        "metrics": flight.metrics,
        "run": {
            "scenario_file": args.config,
            "overrides": list(args.overrides),
            "controller_option": args.controller,
            "seed": args.seed,
            "trace_every": args.trace_every,
        },
        "scenario": scenario_dict(params, config),
        "versions": versions(),
    }
    from mfsmc_jax.engine.results import json_safe

    (out / "metrics.json").write_text(json.dumps(json_safe(record), indent=2, allow_nan=False))
    flight.trace.to_parquet(out / "trace.parquet", index=False)
    title = f"{config.controller}, {source}, seed {args.seed}"
    flight_figure({config.controller: flight.trace}, title=title).savefig(out / "flight.png", dpi=120)
    print(f"\nwrote {out / 'metrics.json'}, {out / 'trace.parquet'}, {out / 'flight.png'}")
    return 0


def _announce_compile(laws: Sequence[str], cache: Path | None) -> None:
    """Say on stderr that the first seconds go into compiling, before any output appears."""
    where = "or loading it from the compile cache" if cache else "the compile cache is off"
    print(
        f"compiling {', '.join(laws)} (one kernel per law, {where}; typically 10-20 s each "
        f"the first time on a laptop CPU)...",
        file=sys.stderr,
        flush=True,
    )


def _simulate_compare(args, params, config, laws, out: Path, cache) -> int:
    """``simulate --compare``: every law on the same scenario and noise, one table and figure."""
    import pandas as pd

    from mfsmc_jax.plotting.flights import flight_figure

    flights = {}
    _announce_compile(laws, cache)
    start = time.perf_counter()
    for law in laws:
        flights[law] = run_flight(
            params, dataclasses.replace(config, controller=law), args.seed, args.trace_every
        )
    wall = time.perf_counter() - start
    source = args.config or "package defaults"
    print(
        f"{', '.join(laws)} | {config.duration:g} s at {config.control_rate:g} Hz | "
        f"seed {args.seed} (same noise for every law) | {source}"
    )
    note = f"compile cache {cache}" if cache else "compile cache off"
    print(f"simulated in {wall:.2f} s wall, compile included ({note})\n")
    print(format_compare({law: f.metrics for law, f in flights.items()}))
    record = {
        "flights": {law: f.metrics for law, f in flights.items()},
        "run": {
            "scenario_file": args.config,
            "overrides": list(args.overrides),
            "compare": laws,
            "seed": args.seed,
            "trace_every": args.trace_every,
        },
        "scenario": scenario_dict(params, config),
        "versions": versions(),
    }
    from mfsmc_jax.engine.results import json_safe

    (out / "metrics.json").write_text(json.dumps(json_safe(record), indent=2, allow_nan=False))
    traces = [f.trace.assign(controller=law) for law, f in flights.items()]
    pd.concat(traces, ignore_index=True).to_parquet(out / "trace.parquet", index=False)
    title = f"{', '.join(laws)}; {source}, seed {args.seed}"
    fig = flight_figure({law: f.trace for law, f in flights.items()}, title=title)
    fig.savefig(out / "flight.png", dpi=120)
    print(
        f"\nwrote {out / 'metrics.json'}, {out / 'trace.parquet'} (column controller), {out / 'flight.png'}"
    )
    return 0


# --------------------------------------------------------------------------------------------
# sweep


def _add_engine_options(p: argparse.ArgumentParser, unit: str) -> None:
    """--engine, --scheduler and --workers: what flies the flights (sweep and margin alike)."""
    p.add_argument(
        "--engine",
        choices=("local", "dask"),
        default="local",
        help=f"what runs the flights: local (this process's devices; the default) or dask (one task per "
        f"{unit} on a dask.distributed cluster; needs mfsmc-jax[cluster]); the results are the same",
    )
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="with --engine dask: join the running cluster whose scheduler is at ADDRESS (tcp://HOST:PORT)",
    )
    p.add_argument(
        "--workers",
        type=_positive_int,
        metavar="N",
        help="with --engine dask: start a local cluster of N worker processes (default: one per CPU core)",
    )


def _check_engine_options(args: argparse.Namespace, command: str) -> bool:
    """UsageError for engine options that do not fit together; True for --engine dask. On the
    local engine it also splits the CPU into --devices (before anything starts JAX's backend)."""
    from mfsmc_jax.engine.parallel import use_cpu_devices

    dask = args.engine == "dask"
    if not dask:
        for option, value in (("--scheduler", args.scheduler), ("--workers", args.workers)):
            if value is not None:
                raise UsageError(
                    f"{command}: {option} {value}: allowed only with --engine dask (this is --engine local)"
                )
        use_cpu_devices(args.devices)
    elif args.scheduler is not None and args.workers is not None:
        raise UsageError(
            f"{command}: --scheduler {args.scheduler} and --workers {args.workers}: allowed: one of them "
            f"(join a running cluster, or start a local one of N workers)"
        )
    elif args.devices is not None:
        raise UsageError(
            f"{command}: --devices {args.devices}: allowed only with --engine local (a Dask worker runs "
            f"each task on one device of its own: start one worker per CPU core or GPU)"
        )
    return dask


def _open_engine(args: argparse.Namespace, dask: bool):
    """``(engine, n_devices)``: a DaskEngine (connected, or its local cluster started: before
    anything is written) and 1 device per worker, or None and the local devices."""
    if not dask:
        return None, _local_devices(args)
    from mfsmc_jax.engine.cluster import DaskEngine

    return DaskEngine(scheduler=args.scheduler, workers=args.workers), 1


def _local_devices(args: argparse.Namespace) -> int:
    """The devices of the local engine: --devices, else every local JAX device."""
    import jax

    available = len(jax.local_devices())
    if args.devices and args.devices > available:
        raise ConfigError(f"--devices {args.devices}: only {available} JAX device(s) here")
    return args.devices or available


def _add_sweep(subparsers) -> None:
    p = subparsers.add_parser(
        "sweep",
        help="run a Monte Carlo sweep config into a results table",
        description="Run every flight of a sweep config (controllers x grid x seeds, random "
        "axes drawn per flight) in compiled, chunked, device-sharded batches; write "
        "DIR/results.parquet, DIR/manifest.json and a copy of the config. Each chunk is saved "
        "as it finishes: --resume continues an interrupted sweep.",
    )
    p.add_argument(
        "config",
        nargs="?",
        metavar="CONFIG.toml",
        help="sweep config (see sweeps/); with --resume it may be left out (DIR's manifest has it)",
    )
    p.add_argument("--out", metavar="DIR", help="results folder (required unless --dry-run)")
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue the sweep already in DIR, with its config and chunk size",
    )
    p.add_argument(
        "--chunk-size",
        type=_positive_int,
        metavar="N",
        help="flights per compiled call (default: the config's, else 512; on --resume: the sweep's)",
    )
    p.add_argument(
        "--devices",
        type=_positive_int,
        metavar="N",
        help="JAX devices to shard over (default: one per CPU core, or all GPUs)",
    )
    p.add_argument(
        "--set",
        dest="overrides",
        action="extend",
        nargs="+",
        default=[],
        metavar="KEY=VALUE",
        help="override a [scenario] or [sweep] key, e.g. --set duration=5 sweep.seeds=2 "
        "'sweep.grid.delay.input=[0, 0.01]'",
    )
    p.add_argument(
        "--dry-run",
        action="store_true",
        help="print flights, kernels, time and memory estimates; run nothing",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_engine_options(p, "chunk")
    p.set_defaults(run=cmd_sweep)


def _resumed_sweep(args: argparse.Namespace):
    """The sweep a ``--resume`` without CONFIG continues: the one DIR's manifest describes."""
    from mfsmc_jax.config.sweep import sweep_from_table
    from mfsmc_jax.engine import results

    if not args.out:
        raise UsageError("sweep: CONFIG.toml or --resume --out DIR is required")
    folder = Path(args.out)
    if not (folder / "manifest.json").is_file():
        raise ConfigError(
            f"--resume --out {args.out}: no manifest.json there; allowed: a folder a sweep was "
            f"started in (or give CONFIG.toml to start one)"
        )
    manifest = results.load_manifest(folder)
    overrides = tuple(manifest.get("overrides", ())) + tuple(args.overrides)
    try:
        return sweep_from_table(manifest["config"], overrides), manifest.get("source")
    except ConfigError as e:
        raise ConfigError(f"{folder / 'manifest.json'}: {e}") from None


def cmd_sweep(args: argparse.Namespace) -> int:
    from mfsmc_jax.engine import sweep

    dask = _check_engine_options(args, "sweep")
    if args.config is None:
        if not args.resume:
            raise UsageError("sweep: CONFIG.toml is required (or --resume --out DIR to continue a sweep)")
        sw, source = _resumed_sweep(args)
    else:
        sw, source = sweep.load_sweep(args.config, tuple(args.overrides)), args.config
    chunk = args.chunk_size or (None if args.resume else sw.chunk_size)
    warning = sweep.final_window_warning(sw)
    if warning:
        print(warning, file=sys.stderr)
    if args.dry_run:
        devices = args.devices or (args.workers if dask else None) or os.cpu_count() or 1
        print(sweep.dry_run_summary(sw, chunk or sw.chunk_size, devices))
        return 0
    if not args.out:
        raise UsageError("sweep: --out DIR is required (or use --dry-run)")
    engine, n_devices = _open_engine(args, dask)  # the client of a cluster computes nothing
    if engine is None:
        enable_compilation_cache()
    start = time.perf_counter()
    try:
        table = sweep.run_sweep(
            sw,
            args.out,
            resume=args.resume,
            chunk_size=chunk,
            n_devices=n_devices,
            progress=not args.quiet,
            source=source if args.config is not None else None,
            engine=engine,
        )
    except sweep.SweepInterrupted as e:
        lost = ("the chunks in flight were" if dask else "the chunk in flight was") + " given up; "
        print(
            f"interrupted: {lost if e.abandoned else ''}{e.flights_done} of {e.n_flights} flights are "
            f"saved in {e.out}; continue with: mfsmc-jax sweep --resume --out {e.out}",
            file=sys.stderr,
            flush=True,
        )
        if e.abandoned and not dask:  # a worker thread still runs its kernel: leave without waiting
            sys.stdout.flush()
            os._exit(130)
        return 130
    else:
        where = engine.describe() if engine is not None else f"{n_devices} device(s)"
    finally:
        if engine is not None:
            engine.close()  # a local cluster's processes end here
    wall = time.perf_counter() - start
    from mfsmc_jax.engine.results import load_manifest

    flown = load_manifest(args.out).get("flights_this_run", len(table))
    before = f", {len(table) - flown} of them from before" if flown < len(table) else ""
    print(f"{len(table)} of {sw.n_flights} flights ({flown} flown in {wall:.1f} s on {where}{before})")
    if len(table):
        print(sweep.summary(table).to_string(float_format=lambda v: f"{v:.4g}"))
    print(f"wrote {Path(args.out) / 'results.parquet'} and manifest.json")
    return 0


# --------------------------------------------------------------------------------------------
# plot

PLOT_FORMATS = ("png", "pdf", "svg")
DEFAULT_PLOT_METRICS = ("rms_z", "rms_phi", "rms_theta", "rms_psi")


def _add_plot(subparsers) -> None:
    p = subparsers.add_parser(
        "plot",
        help="draw stability maps, RMS maps and error distributions of a sweep",
        description="Draw the figures of a sweep results folder into DIR/figures: the fraction "
        "of seeds stable over two axes (one panel per controller, 50% contour), the median of "
        "each metric over the stable flights and its 95th percentile where every cell holds 20 "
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
    p.set_defaults(run=cmd_plot)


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


def cmd_plot(args: argparse.Namespace) -> int:
    from mfsmc_jax import plotting as plots
    from mfsmc_jax.engine import results

    folder = Path(args.dir)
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
    _output_dir(str(out))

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
                    plots.rms_map(table, x, y, m, stat, controllers, title=title(f"{stat} per cell")),
                    f"{m}_{stat}_{x}_{y}",
                )
        for kind in ("violin", "ecdf"):
            save(plots.rms_distribution(shown, m, "controller", kind, title=title(kind)), f"{m}_{kind}")
    if flights:
        enable_compilation_cache()
        fig = plots.time_series(folder, flights)
        save(fig, "flights_" + "_".join(f"{law}-{fid}" for law, fid in flights))
    from mfsmc_jax.plotting import page

    pngs = [f for f in written if f.suffix == ".png"]
    index = out.parent / "index.html" if out == folder / "figures" else out / "index.html"
    page.write_index(folder, shown, manifest, page.figure_entries(folder, manifest, pngs), out=index)
    print(f"wrote {index} (open it in a browser: every figure with what it shows)")
    print(f"{len(written)} figure files in {out}")
    return 0


# --------------------------------------------------------------------------------------------
# report


def _add_report(subparsers) -> None:
    p = subparsers.add_parser(
        "report",
        help="the paper's simulation claims, one by one, from sweep results",
        description="Read sweep results folders (e.g. those of sweeps/paper/*.toml), recognise "
        "which claim of the paper each tests (the '# paper-claim: ROLE' line of DIR/sweep.toml, "
        "else the folder name), and write a Markdown report: per claim the paper's words, the "
        "measurements with 95%% confidence intervals, checks and a verdict by a fixed rule "
        "(see mfsmc_jax/report/), and small PNG figures.",
    )
    p.add_argument(
        "dirs", nargs="+", metavar="DIR", help="results folders written by `mfsmc-jax sweep --out DIR`"
    )
    p.add_argument("--out", default="report.md", metavar="FILE.md", help="report file (default: report.md)")
    p.add_argument(
        "--figures",
        metavar="FOLDER",
        help="where to write the figures (default: img/report next to the report)",
    )
    p.add_argument("--no-figures", action="store_true", help="write no figures")
    p.set_defaults(run=cmd_report)


def cmd_report(args: argparse.Namespace) -> int:
    from mfsmc_jax import report

    if args.no_figures and args.figures:
        raise UsageError("report: --figures and --no-figures exclude each other")
    figures = False if args.no_figures else (args.figures or True)
    rep = report.write_report(args.dirs, args.out, figures)
    for c in rep.claims:
        print(f"({c.claim.letter}) {c.claim.title}: {c.shown_verdict}")
    if rep.missing:
        names = ", ".join(r.name for r in rep.missing)
        print(
            f"warning: {len(rep.missing)} of the sweeps the claims read were not given ({names}); "
            f"verdicts resting on part of their inputs are marked. All of them: sweeps/paper/*.toml",
            file=sys.stderr,
        )
    extra = f" and {len(rep.figures)} figure(s)" if rep.figures else ""
    print(f"wrote {args.out}{extra}")
    return 0


# --------------------------------------------------------------------------------------------
# margin


def _add_margin(subparsers) -> None:
    p = subparsers.add_parser(
        "margin",
        help="find the critical value of one parameter by bisection, per law and point",
        description="For every grid point of a sweep config's other grid axes and every law, find "
        "the value of --axis where the fraction of stable seeds crosses 50%%, by bracketing "
        "[--lo, --hi] and bisecting to --tol, all points batched per step (see "
        "mfsmc_jax/engine/margin.py; it assumes one crossing in the range). Writes DIR/margins.parquet, "
        "DIR/flights.parquet, DIR/manifest.json and DIR/margins.png.",
    )
    p.add_argument("config", metavar="CONFIG.toml", help="sweep config (see sweeps/margins.toml)")
    p.add_argument(
        "--axis",
        required=True,
        metavar="PATH",
        help="float parameter to search, by dotted path, e.g. delay.input",
    )
    p.add_argument("--lo", required=True, type=float, metavar="A", help="low end of the range")
    p.add_argument("--hi", required=True, type=float, metavar="B", help="high end of the range")
    p.add_argument("--tol", type=float, metavar="T", help="bracket width to reach (default: (B - A) / 64)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (new or empty)")
    p.add_argument(
        "--devices",
        type=_positive_int,
        metavar="N",
        help="JAX devices to shard over (default: one per CPU core, or all GPUs)",
    )
    p.add_argument(
        "--set",
        dest="overrides",
        action="extend",
        nargs="+",
        default=[],
        metavar="KEY=VALUE",
        help="override a [scenario] key, e.g. --set duration=5",
    )
    p.add_argument(
        "--linear",
        action="store_true",
        help="also the linear prediction: where lin_growth of mfsmc_jax.analysis.linear crosses 0",
    )
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    _add_engine_options(p, "batch of a bisection step")
    p.set_defaults(run=cmd_margin)


def cmd_margin(args: argparse.Namespace) -> int:
    from mfsmc_jax.config import margin as margin_config
    from mfsmc_jax.engine import margin, sweep

    # Validation starts no JAX backend: every mistake is reported before the devices are set up.
    search = margin_config.load(
        args.config,
        args.axis,
        args.lo,
        args.hi,
        args.tol,
        overrides=tuple(args.overrides),
        linear=args.linear,
    )
    margin_config.check_out_dir(args.out)
    engine, n_devices = _open_engine(args, _check_engine_options(args, "margin"))
    for note in search.notes:
        print(note, file=sys.stderr)
    warning = sweep.final_window_warning(search.plans[0].sweep)
    if warning:
        print(warning, file=sys.stderr)
    log = None if args.quiet else (lambda line: print(line, file=sys.stderr, flush=True))
    try:
        enable_compilation_cache()
        margin.probe_linear(search)  # a law the linear analysis refuses: error before any flight
        result = margin.run(search, n_devices, log, engine)
        where = engine.describe() if engine is not None else f"{n_devices} device(s)"
    except KeyboardInterrupt:
        print(
            f"interrupted: nothing written to {args.out} (a margin search keeps no partial results)",
            file=sys.stderr,
        )
        return 130
    finally:
        if engine is not None:
            engine.close()
    print(margin.summary(result))
    print(f"{result.seconds:.1f} s on {where}")
    files = margin.write_outputs(result, args.out, versions())
    print("wrote " + ", ".join(str(f) for f in files))
    return 0


# --------------------------------------------------------------------------------------------
# tune


def _add_search_options(p: argparse.ArgumentParser, command: str, set_help: str) -> None:
    """The options tune and falsify share: the law, the output folder, the budget in flights, the
    optimiser's seed, devices, overrides, quiet, and the engine."""
    p.add_argument("--controller", required=True, metavar="NAME", help=f"the control law to {command}")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (new or empty)")
    p.add_argument(
        "--budget",
        type=_positive_int,
        metavar="FLIGHTS",
        help="flights to spend, at least one generation (population x flights per candidate); "
        "default: 30 generations",
    )
    p.add_argument(
        "--seed",
        type=_seed,
        default=0,
        help="seed of the optimiser's sampling (default 0); the flights' noise follows the config's sweep.seed",
    )
    p.add_argument(
        "--devices",
        type=_positive_int,
        metavar="N",
        help="JAX devices to shard over (default: one per CPU core, or all GPUs)",
    )
    p.add_argument(
        "--set", dest="overrides", action="extend", nargs="+", default=[], metavar="KEY=VALUE", help=set_help
    )
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    _add_engine_options(p, "worker's share of a generation")


def _add_tune(subparsers) -> None:
    p = subparsers.add_parser(
        "tune",
        help="optimise a law's gains by CMA-ES over a sweep config's flights",
        description="Tune the gains of one control law by CMA-ES (the cma package) over the flights "
        "of a tune config (a sweep config plus a [tune] table: gains, bounds, population, sigma0, "
        "holdout_seeds, holdout_seed, [tune.cost]; see mfsmc_jax/config/tune.py and "
        "sweeps/tune_pid_roll.toml). Every candidate flies the same flights (common noise); each "
        "generation is one batch. Writes DIR/tuned.toml (a complete scenario: `mfsmc-jax simulate "
        "DIR/tuned.toml` flies the tuned law), DIR/history.parquet (after every generation), "
        "DIR/manifest.json (with the tuning effort), DIR/convergence.png, DIR/tune.toml (the config) "
        "and, with held-out flights, DIR/holdout.parquet (start and tuned gains on other noise).",
    )
    p.add_argument("config", metavar="CONFIG.toml", help="tune config (see sweeps/tune_pid_roll.toml)")
    _add_search_options(
        p,
        "tune",
        "override a [scenario], [sweep] or [tune] key, e.g. --set duration=1 sweep.seeds=2 "
        "tune.population=6 tune.cost.unstable=50",
    )
    p.set_defaults(run=cmd_tune)


def cmd_tune(args: argparse.Namespace) -> int:
    from mfsmc_jax.config import tune as tune_config

    # Validation starts no JAX backend: every mistake is reported before the devices are set up.
    tune = tune_config.load_tune(args.config, args.controller, args.budget, args.seed, args.overrides)
    tune_config.check_out_dir(args.out)
    from mfsmc_jax.engine import sweep as sweep_engine
    from mfsmc_jax.engine import tune as engine

    cluster, n_devices = _open_engine(args, _check_engine_options(args, "tune"))
    warning = sweep_engine.final_window_warning(tune.sweep)
    if warning:
        print(warning, file=sys.stderr)
    out = _output_dir(args.out)
    log = None if args.quiet else (lambda line: print(line, file=sys.stderr, flush=True))
    print(
        f"tuning {tune.controller}: {len(tune.gains)} gain(s), population {tune.population}, "
        f"{tune.flights_per_candidate} flight(s) per candidate, {tune.generations} generation(s) "
        f"= {tune.generations * tune.flights_per_generation} of --budget {tune.budget} flights",
        file=sys.stderr,
        flush=True,
    )
    enable_compilation_cache()
    device = cluster.describe() if cluster is not None else None
    try:
        run = engine.run(tune, out, n_devices, log, threaded=True, engine=cluster)
    finally:
        if cluster is not None:
            cluster.close()
    if run.result.generations == 0:
        print(f"interrupted before the first generation finished: nothing written to {out}", file=sys.stderr)
        return 130
    files = engine.write_outputs(run, out, versions(), source=args.config, device=device)
    print(engine.summary(run))
    print("wrote " + ", ".join(str(f) for f in files))
    if run.result.interrupted:
        print(
            f"interrupted: the {run.result.generations} finished generation(s) are kept in "
            f"{out / 'history.parquet'} (tuned.toml holds the best so far); tune has no --resume: "
            f"run the same command again with a new --out to restart the search",
            file=sys.stderr,
        )
        return 130
    return 0


# --------------------------------------------------------------------------------------------
# falsify


def _add_falsify(subparsers) -> None:
    p = subparsers.add_parser(
        "falsify",
        help="search a box of uncertain parameters for a law's worst flight (CMA-ES)",
        description="Search a box of uncertain parameters (a falsify config: a sweep config plus a "
        "[falsify] table: box, objective, stop_at_unstable, population, sigma0, [falsify.cost]; see "
        "mfsmc_jax/config/falsify.py and sweeps/falsify_pid_delay.toml) for the worst flight of one "
        "control law, by CMA-ES maximising a robustness cost; each generation is one batch. Writes "
        "DIR/worst.toml (a complete scenario of the worst flight; its header says how to re-fly it "
        "on its noise), DIR/history.parquet (after every generation), DIR/flights.parquet, "
        "DIR/manifest.json and DIR/worst_flight.png.",
    )
    p.add_argument("config", metavar="CONFIG.toml", help="falsify config (see sweeps/falsify_pid_delay.toml)")
    _add_search_options(
        p,
        "falsify",
        "override a [scenario], [sweep] or [falsify] key, e.g. --set duration=5 "
        "falsify.objective=peak 'falsify.box.delay.input=[0, 0.3]'",
    )
    p.set_defaults(run=cmd_falsify)


def cmd_falsify(args: argparse.Namespace) -> int:
    from mfsmc_jax.config import falsify as falsify_config

    # Validation starts no JAX backend: every mistake is reported before the devices are set up.
    falsify = falsify_config.load_falsify(
        args.config, args.controller, args.budget, args.seed, args.overrides
    )
    falsify_config.check_out_dir(args.out)
    from mfsmc_jax.engine import falsify as engine

    cluster, n_devices = _open_engine(args, _check_engine_options(args, "falsify"))
    out = _output_dir(args.out)
    log = None if args.quiet else (lambda line: print(line, file=sys.stderr, flush=True))
    f = falsify
    print(
        f"falsifying {f.controller}: {len(f.paths)} box axis/axes, objective {f.objective}, population "
        f"{f.population}, {f.flights_per_candidate} flight(s) per candidate, {f.generations} generation(s) "
        f"= {f.generations * f.flights_per_generation} of --budget {f.budget} flights"
        + (", stopping at the first unstable flight" if f.stop_at_unstable else ""),
        file=sys.stderr,
        flush=True,
    )
    enable_compilation_cache()
    try:
        run = engine.run(f, out, n_devices, log, threaded=True, engine=cluster)
    finally:
        if cluster is not None:
            cluster.close()
    if run.result.generations == 0 or run.evaluator.worst is None:
        print(f"interrupted before the first generation finished: nothing written to {out}", file=sys.stderr)
        return 130
    files = engine.write_outputs(run, out, versions())
    print(engine.summary(run))
    print("wrote " + ", ".join(str(p) for p in files))
    if run.result.interrupted:
        print(
            f"interrupted: the {run.result.generations} finished generation(s) are kept in "
            f"{out / 'history.parquet'} (worst.toml holds the worst flight so far); falsify has no "
            f"--resume: run the same command again with a new --out to restart the search",
            file=sys.stderr,
        )
        return 130
    return 0


# --------------------------------------------------------------------------------------------
# Entry point


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="mfsmc-jax",
        description="Closed-loop quadrotor simulation: model-free sliding mode control vs PID.",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    scenario = _scenario_arguments()
    _add_simulate(subparsers, scenario)
    _add_sweep(subparsers)
    _add_plot(subparsers)
    _add_report(subparsers)
    _add_margin(subparsers)
    _add_tune(subparsers)
    _add_falsify(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    parser = build_parser()
    args = None
    try:
        args = parser.parse_args(argv)
        return args.run(args)
    except (UsageError, ConfigError) as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        hint = ""
        out = getattr(args, "out", None)
        if getattr(args, "command", None) == "sweep" and out:
            hint = f"; finished chunks are kept: continue with: mfsmc-jax sweep --resume --out {out}"
        print(f"\ninterrupted{hint}", file=sys.stderr)
        return 130
    except SystemExit as e:  # --help, --version
        return e.code if isinstance(e.code, int) else 0


if __name__ == "__main__":
    raise SystemExit(main())
