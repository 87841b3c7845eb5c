"""``mfsmc-jax estimate``: the failure probability of one law under the distribution of a sweep
config's ``[sweep.random]`` axes and the sensor noise, with its 95% interval
(:mod:`mfsmc_jax.config.estimate`, :mod:`mfsmc_jax.engine.estimate`, :mod:`mfsmc_jax.outputs.estimate`)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mfsmc_jax.cli.options import (
    EXIT_INTERRUPTED,
    EXIT_UNTRUSTED,
    add_devices,
    add_engine_options,
    add_overrides,
    check_engine_options,
    open_engine,
    output_dir,
    positive_int,
    progress_log,
    seed,
)
from mfsmc_jax.runtime import enable_compilation_cache, versions


def positive_float(text: str) -> float:
    """An argparse type: a finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        value = -1.0
    if not (value > 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"{text!r}: allowed: a finite number > 0")
    return value


def run_estimate(args: argparse.Namespace) -> int:
    """Validate (no JAX backend yet), check the folder, open the engine, estimate, write, report."""
    from mfsmc_jax.config.estimate import load_estimate

    job = load_estimate(
        args.config, args.controller, args.method, args.budget, args.target_cov, args.seed, args.overrides
    )
    from mfsmc_jax.engine import estimate as engine

    engine.check_resume(job, Path(args.out), args.resume)
    cluster, n_devices = open_engine(args, check_engine_options(args, "estimate"))
    out = output_dir(args.out)
    log = progress_log(args.quiet)
    print(
        f"estimating P({job.event.describe()}) of {job.controller} by {job.method}: "
        f"{len(job.paths)} uncertain parameter(s), budget {job.budget} flights, target c.o.v. {job.target_cov:g}",
        file=sys.stderr,
        flush=True,
    )
    enable_compilation_cache()
    try:
        run = engine.run(job, out, n_devices, log, threaded=True, engine=cluster, resume=args.resume)
    finally:
        if cluster is not None:
            cluster.close()
    from mfsmc_jax.outputs import estimate as outputs

    files = outputs.write_outputs(run, out, versions())
    print(outputs.summary(run))
    print("wrote " + ", ".join(str(f) for f in files))
    if run.interrupted:
        print(
            f"interrupted: the {len(run.flights)} flights flown are kept in {out}; continue with the "
            f"same command and --resume",
            file=sys.stderr,
        )
        return EXIT_INTERRUPTED
    if run.estimate is not None and not run.estimate.trustworthy:
        print(outputs.warning(run), file=sys.stderr)
        return EXIT_UNTRUSTED
    return 0


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "estimate",
        help="the probability that a law fails under uncertain parameters and noise, with its 95%% interval",
        description="Estimate P(failure) of one control law when the parameters of the config's "
        "[sweep.random] table are drawn from their (truncated) laws and every flight flies its own "
        "noise, with a 95% confidence interval: crude Monte Carlo (stopped at a number of failures; exact "
        "interval), importance sampling (cross-entropy, defensive Gaussian mixture; bootstrap interval) "
        "or subset simulation (Au & Beck; the fully correlated levels' bound, or the spread of runs). An "
        "optional [estimate] table sets the failure event (default: status unstable; or e.g. "
        "'max_z > 0.5') and the method's settings (see mfsmc_jax/config/estimate.py and "
        "sweeps/estimate_mass.toml). Each batch is one vmapped call. Writes DIR/estimate.json, "
        "DIR/flights.parquet, DIR/manifest.json, DIR/convergence.png, DIR/failures.png; Ctrl-C keeps "
        "the flights flown and --resume continues. Exit status: 0 a result to trust; 3 a result "
        'not to trust (estimate.json\'s "trustworthy": false and its "reasons", also printed on '
        "stderr with what to do: a larger budget, another method, a crude run); 2 a mistake in the "
        "input (nothing flown); 130 interrupted.",
    )
    p.add_argument("config", metavar="CONFIG.toml", help="estimate config (see sweeps/estimate_mass.toml)")
    p.add_argument("--controller", required=True, metavar="NAME", help="the control law")
    p.add_argument(
        "--out", required=True, metavar="DIR", help="output folder (new or empty, or one to --resume)"
    )
    p.add_argument(
        "--method",
        choices=("mixture", "crude", "importance", "subset"),  # analysis.rare.METHODS
        help="the estimator (default: [estimate] method, else mixture)",
    )
    p.add_argument(
        "--budget",
        type=positive_int,
        metavar="FLIGHTS",
        help="flights at most (default: [estimate] budget, else 20000)",
    )
    p.add_argument(
        "--target-cov",
        type=positive_float,
        metavar="X",
        help="stop once the estimator's coefficient of variation is at most X (default 0.15: about a +-30%% interval)",
    )
    p.add_argument(
        "--seed", type=seed, default=0, help="seed of the sampler and of the flights' noise (default 0)"
    )
    p.add_argument("--resume", action="store_true", help="continue the estimate in --out (same command line)")
    add_devices(p)
    add_overrides(
        p, "override a [scenario], [sweep] or [estimate] key, e.g. --set duration=3 estimate.batch=500"
    )
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    add_engine_options(p, "worker's share of a batch")
    p.set_defaults(run=run_estimate)
