"""``mfsmc-jax margin``: the critical value of one parameter by batched bisection."""

from __future__ import annotations

import argparse
import sys

from mfsmc_jax.cli.options import (
    EXIT_INTERRUPTED,
    add_devices,
    add_engine_options,
    add_overrides,
    check_engine_options,
    open_engine,
    progress_log,
)
from mfsmc_jax.runtime import enable_compilation_cache, versions


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "margin",
        help="find the critical value of one parameter by bisection, per law and point",
        description="For every grid point of a sweep config's other grid axes and every law, find "
        "the value of --axis where the fraction of stable seeds crosses 50%, by bracketing "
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
    add_devices(p)
    add_overrides(p, "override a [scenario] key, e.g. --set duration=5")
    p.add_argument(
        "--linear",
        action="store_true",
        help=(
            "also the linear prediction: where lin_growth_att (attitude) and lin_growth_z (the "
            "altitude stand-in) of mfsmc_jax.analysis.linear cross 0"
        ),
    )
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    add_engine_options(p, "batch of a bisection step")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    # JAX, pandas and matplotlib: only once the command runs
    from mfsmc_jax.config import margin as margin_config
    from mfsmc_jax.engine import margin, sweep
    from mfsmc_jax.engine.folders import refuse_other_kind
    from mfsmc_jax.outputs.margin import write_outputs

    refuse_other_kind(args.out, "margin")  # another command's folder: not a byte of it changes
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
    engine, n_devices = open_engine(args, check_engine_options(args, "margin"))
    for note in search.notes:
        print(note, file=sys.stderr)
    warning = sweep.final_window_warning(search.plans[0].sweep)
    if warning:
        print(warning, file=sys.stderr)
    try:
        enable_compilation_cache()
        margin.probe_linear(search)  # a law the linear analysis refuses: error before any flight
        result = margin.run(search, n_devices, progress_log(args.quiet), engine)
        where = engine.describe() if engine is not None else f"{n_devices} device(s)"
    except KeyboardInterrupt:
        print(
            f"interrupted: nothing written to {args.out} (a margin search keeps no partial results)",
            file=sys.stderr,
        )
        return EXIT_INTERRUPTED
    finally:
        if engine is not None:
            engine.close()
    print(margin.summary(result))
    print(f"{result.seconds:.1f} s on {where}")
    files = write_outputs(result, args.out, versions())
    print("wrote " + ", ".join(str(f) for f in files))
    return 0
