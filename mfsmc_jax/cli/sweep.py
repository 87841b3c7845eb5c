"""``mfsmc-jax sweep``: a sweep config's flights into a results folder (resumable)."""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from mfsmc_jax.cli.options import (
    EXIT_INTERRUPTED,
    UsageError,
    add_devices,
    add_engine_options,
    add_overrides,
    check_engine_options,
    open_engine,
    positive_int,
)
from mfsmc_jax.config import ConfigError
from mfsmc_jax.runtime import enable_compilation_cache


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "sweep",
        help="run a Monte Carlo sweep config into a results table",
        description="Run every flight of a sweep config (controllers x grid x seeds, random "
        "axes drawn per flight) in compiled, chunked batches split over the devices; write "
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
        type=positive_int,
        metavar="N",
        help="flights per compiled call (default: the config's, else 4096; on --resume: the sweep's)",
    )
    add_devices(p)
    add_overrides(
        p,
        "override a [scenario] or [sweep] key, e.g. --set duration=5 sweep.seeds=2 "
        "'sweep.grid.delay.input=[0, 0.01]'",
    )
    p.add_argument(
        "--dry-run",
        action="store_true",
        help="print flights, kernels, time and memory estimates; run nothing",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_engine_options(p, "chunk")
    p.set_defaults(run=run)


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


def run(args: argparse.Namespace) -> int:
    from mfsmc_jax.engine import results, sweep  # JAX and pandas: only once the command runs
    from mfsmc_jax.engine.folders import refuse_other_kind

    refuse_other_kind(args.out, "sweep")  # another command's folder: not a byte of it changes
    dask = check_engine_options(args, "sweep")
    if args.config is None:
        if not args.resume:
            raise UsageError("sweep: CONFIG.toml is required (or --resume --out DIR to continue a sweep)")
        sw, source = _resumed_sweep(args)
    else:
        sw, source = sweep.load_sweep(args.config, tuple(args.overrides)), args.config
    chunk = args.chunk_size or (None if args.resume else sw.chunk_size)
    warning = sweep.final_window_warning(sw)
    if warning and not args.resume:  # a resumed sweep's start said it (and a changed one is refused)
        print(warning, file=sys.stderr)
    if args.dry_run:
        devices = args.devices or (args.workers if dask else None) or os.cpu_count() or 1
        print(sweep.dry_run_summary(sw, chunk or sw.chunk_size, devices))
        return 0
    if not args.out:
        raise UsageError("sweep: --out DIR is required (or use --dry-run)")
    engine, n_devices = open_engine(args, dask)  # the client of a cluster computes nothing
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
        saved = e.saved
        lost = ("the chunks in flight were" if dask else "the chunk in flight was") + " given up; "
        print(
            f"interrupted: {lost if e.abandoned else ''}{saved.flights_done} of {saved.n_flights} flights "
            f"are saved in {saved.out}; continue with: mfsmc-jax sweep --resume --out {saved.out}",
            file=sys.stderr,
            flush=True,
        )
        if e.abandoned and not dask:  # a worker thread still runs its kernel: leave without waiting
            sys.stdout.flush()
            os._exit(EXIT_INTERRUPTED)
        return EXIT_INTERRUPTED
    else:
        where = engine.describe() if engine is not None else f"{n_devices} device(s)"
    finally:
        if engine is not None:
            engine.close()  # a local cluster's processes end here
    wall = time.perf_counter() - start
    flown = results.load_manifest(args.out).get("flights_this_run", len(table))
    before = f", {len(table) - flown} of them from before" if flown < len(table) else ""
    print(f"{len(table)} of {sw.n_flights} flights ({flown} flown in {wall:.1f} s on {where}{before})")
    if len(table):
        print(sweep.summary(table).to_string(float_format=lambda v: f"{v:.4g}"))
        print("median RMS errors over the flights that did not diverge (column RMS over)")
    print(f"wrote {Path(args.out) / 'results.parquet'} and manifest.json")
    return 0
