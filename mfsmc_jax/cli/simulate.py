"""``mfsmc-jax simulate``: one flight (or several laws on the same noise), its table and files."""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from mfsmc_jax.cli.options import flight_id, output_dir, positive_int, scenario_from_args, seed
from mfsmc_jax.config import ConfigError, scenario_dict, validate_value
from mfsmc_jax.config.scenario import scenario_noise
from mfsmc_jax.engine.flights import DEFAULT_TRACE_EVERY, Flight, run_flight
from mfsmc_jax.names import METRIC_SCALAR_ROWS, METRIC_TABLE_BLOCKS, metric_unit
from mfsmc_jax.runtime import enable_compilation_cache, versions

if TYPE_CHECKING:
    from mfsmc_jax.params import Params, SimConfig

# The printed table: the schema's blocks of rows under a header of four columns (each row a
# family ``<prefix>_<column>``; a metric family the schema's blocks do not name joins the first
# block whose columns it has, labelled by its prefix; rows whose values are all NaN, the boundary
# layers of PID, are left out), then the single values with their row labels.
TABLE_BLOCKS = METRIC_TABLE_BLOCKS
SCALAR_LABELS = METRIC_SCALAR_ROWS
LABEL_WIDTH = 27
CELL_WIDTH = 13  # '-0.000958719' and a space


# --------------------------------------------------------------------------------------------
# The printed tables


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
    blocks = [
        (header, [(_with_unit(label, fields, header), fields) for label, fields in rows])
        for header, rows in blocks
    ]
    return blocks + [((), scalars)]


def _with_unit(label: str, fields: tuple[str, ...], header: tuple[str, ...]) -> str:
    """``label`` with the row's unit where the header's columns do not give it: ``[1/s]`` for a
    unit common to the row, ``[per s]`` for each column's unit per second."""
    if "[" in label:
        return label
    units = [metric_unit(f) for f in fields]
    columns = [h[h.find("[") + 1 : -1] if h.endswith("]") else None for h in header]
    if units == columns or not any(units):
        return label
    if all(c and u == f"{c}/s" for u, c in zip(units, columns)):
        return f"{label} [per s]"
    if len(set(units)) == 1:
        return f"{label} [{units[0]}]"
    return label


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
# The command


def add_parser(subparsers, scenario: argparse.ArgumentParser) -> None:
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
    p.add_argument(
        "--seed",
        type=seed,
        help="master seed of the sensor noise (default: the scenario's [noise] seed, else 0): the "
        "noise of flight --flight of a sweep with sweep.seed = SEED",
    )
    p.add_argument(
        "--flight",
        type=flight_id,
        metavar="ID",
        help="flight id of that sweep whose noise to fly (default: the scenario's [noise] flight, "
        "else 0); with the flight's axis values in the scenario it re-flies that sweep flight",
    )
    p.add_argument(
        "--trace-every",
        type=positive_int,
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
    p.set_defaults(run=run)


def _flight_note(args: argparse.Namespace) -> str:
    note = f", flight {args.flight}" if args.flight else ""
    return note + (" (the scenario's [noise])" if args.noise_from_file else "")


def _noise_key(args: argparse.Namespace) -> None:
    """``args.seed`` and ``args.flight``: the options, else the scenario's ``[noise]`` table,
    else 0 (``args.noise_from_file``: the table gave one of them)."""
    noise = scenario_noise(args.config)
    args.noise_from_file = noise is not None and (args.seed is None or args.flight is None)
    if args.seed is None:
        args.seed = noise.seed if noise else 0
    if args.flight is None:
        args.flight = noise.flight if noise else 0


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


def run(args: argparse.Namespace) -> int:
    params, config = scenario_from_args(args)
    _noise_key(args)
    if args.trace_every > config.n_ticks:
        raise ConfigError(
            f"--trace-every {args.trace_every}: more than the flight's {config.n_ticks} ticks; "
            f"allowed: 1..{config.n_ticks}"
        )
    laws = _compare_laws(args.compare)
    from mfsmc_jax.engine.folders import refuse_other_kind

    refuse_other_kind(args.out, "simulate")  # another command's folder: not a byte of it changes
    out = output_dir(args.out)
    cache = enable_compilation_cache()
    if laws:
        return _simulate_compare(args, params, config, laws, out, cache)

    _announce_compile([config.controller], cache)
    start = time.perf_counter()
    flight = run_flight(params, config, args.seed, args.trace_every, args.flight)
    wall = time.perf_counter() - start

    source = args.config or "package defaults"
    print(
        f"controller {config.controller} | {config.duration:g} s at {config.control_rate:g} Hz "
        f"({config.n_ticks} ticks) | seed {args.seed}{_flight_note(args)} | {source}"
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
            "flight": args.flight,
            "trace_every": args.trace_every,
        },
        "scenario": scenario_dict(params, config),
        "versions": versions(),
    }
    title = f"{config.controller}, {source}, seed {args.seed}"
    files = _write({config.controller: flight}, out, record, title, compare=False)
    print(f"\nwrote {', '.join(str(f) for f in files)}")
    return 0


def _write(flights: dict[str, Flight], out: Path, record: dict, title: str, *, compare: bool) -> list[Path]:
    from mfsmc_jax.outputs.simulate import write_flights  # matplotlib: only once a flight is flown

    return write_flights(out, flights, record, title, compare=compare)


def _announce_compile(laws: Sequence[str], cache: Path | None) -> None:
    """Say on stderr that the first seconds go into compiling, before any output appears."""
    where = "or loading it from the compile cache" if cache else "the compile cache is off"
    print(
        f"compiling {', '.join(laws)} (one kernel per law, {where}; typically 10-20 s each "
        f"the first time on a laptop CPU)...",
        file=sys.stderr,
        flush=True,
    )


def _simulate_compare(
    args: argparse.Namespace,
    params: Params,
    config: SimConfig,
    laws: list[str],
    out: Path,
    cache: Path | None,
) -> int:
    """``simulate --compare``: every law on the same scenario and noise, one table and figure."""
    flights = {}
    _announce_compile(laws, cache)
    start = time.perf_counter()
    for law in laws:
        flights[law] = run_flight(
            params, dataclasses.replace(config, controller=law), args.seed, args.trace_every, args.flight
        )
    wall = time.perf_counter() - start
    source = args.config or "package defaults"
    print(
        f"{', '.join(laws)} | {config.duration:g} s at {config.control_rate:g} Hz | "
        f"seed {args.seed}{_flight_note(args)} (same noise for every law) | {source}"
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
            "flight": args.flight,
            "trace_every": args.trace_every,
        },
        "scenario": scenario_dict(params, config),
        "versions": versions(),
    }
    title = f"{', '.join(laws)}; {source}, seed {args.seed}"
    metrics, trace, figure = _write(flights, out, record, title, compare=True)
    print(f"\nwrote {metrics}, {trace} (column controller), {figure}")
    return 0
