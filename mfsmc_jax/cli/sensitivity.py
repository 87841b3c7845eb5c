"""``mfsmc-jax sensitivity``: which uncertain parameter drives a law's errors and failures (Sobol'
indices over a sweep config's ``[sweep.random]``; resumable)."""

from __future__ import annotations

import argparse
import os
import sys

from mfsmc_jax.cli.options import (
    EXIT_INTERRUPTED,
    add_devices,
    add_overrides,
    local_devices,
    output_dir,
    positive_int,
    seed,
)
from mfsmc_jax.runtime import enable_compilation_cache, versions


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "sensitivity",
        help="Sobol' indices: which uncertain parameter drives a law's errors and failures",
        description="Global variance-based sensitivity of one control law: Sobol' first-order (S1) "
        "and total (ST) indices, with 95% bootstrap intervals, of per-flight metrics to each "
        "uncertain parameter of a sweep config's [sweep.random] table (its distributions; min/max "
        "truncate) and to the sensor noise. A Saltelli design of n (d + 3) flights (scrambled "
        "Sobol' points, scipy.stats.qmc; the indices by scipy.stats.sobol_indices); an index "
        "whose interval is too wide to rank it is reported unresolved, with the flights that would "
        "resolve it. Which inputs drive failure, from the failures themselves: each input's "
        "distribution among them against its law (Kolmogorov-Smirnov, 95% DKW interval), from the "
        "design's A and B flights and from an estimate's weighted failures (--failures). Writes "
        "DIR/sobol.parquet, DIR/sobol.png, DIR/regional.parquet, DIR/regional.png, "
        "DIR/flights.parquet and DIR/manifest.json; chunks are "
        "saved as they finish (Ctrl-C keeps them, --resume continues). See mfsmc_jax/engine/"
        "sensitivity.py and sweeps/sensitivity_paper.toml.",
    )
    p.add_argument("config", metavar="CONFIG.toml", help="sweep config with a [sweep.random] table")
    p.add_argument("--controller", required=True, metavar="NAME", help="the control law")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (new or empty, or --resume)")
    p.add_argument(
        "--budget",
        type=positive_int,
        metavar="FLIGHTS",
        help="flights to spend: n (d + 3) of them are flown, n the largest power of two that fits "
        "(at least 16); default n = 256",
    )
    p.add_argument(
        "--metric",
        dest="metrics",
        action="extend",
        nargs="+",
        metavar="M",
        help="metrics to apportion (default rms_z rms_phi rms_theta rms_psi unstable; unstable is the "
        "failure indicator, any per-flight metric is allowed)",
    )
    p.add_argument(
        "--seed",
        type=seed,
        help="seed of the design, the flights' noise keys and the bootstrap (default: the config's sweep.seed)",
    )
    p.add_argument(
        "--failures",
        metavar="EST_DIR",
        help="a finished `mfsmc-jax estimate` folder of the same law and config (crude or importance): "
        "its weighted failures also say which inputs drive failure (regional.parquet), where the "
        "design's own A and B flights hold too few failures",
    )
    p.add_argument("--resume", action="store_true", help="continue the run already in DIR")
    p.add_argument(
        "--chunk-size",
        type=positive_int,
        metavar="N",
        help="flights per compiled call (default: the config's sweep.chunk_size); the numbers do not depend on it",
    )
    add_devices(p)
    add_overrides(
        p,
        "override a [scenario] or [sweep] key, e.g. --set duration=5 'sweep.random.plant.kt={ uniform = [0.1, 0.3] }'",
    )
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from mfsmc_jax.config.errors import require_new_folder
    from mfsmc_jax.config.sensitivity import load_sensitivity
    from mfsmc_jax.engine.folders import refuse_other_kind

    refuse_other_kind(args.out, "sensitivity")  # another command's folder: not a byte of it changes
    # Validation starts no JAX backend: every mistake is reported before the devices are set up.
    sens = load_sensitivity(
        args.config, args.controller, args.budget, args.metrics, args.seed, args.overrides
    )
    failures = None
    if args.failures is not None:
        from mfsmc_jax.engine.sensitivity import estimate_failures

        failures = estimate_failures(sens, args.failures)
    if not args.resume:
        require_new_folder(args.out, "or --resume to continue a run")
    from mfsmc_jax.engine import parallel

    parallel.use_cpu_devices(args.devices)
    from mfsmc_jax.engine import sensitivity as engine  # JAX, pandas: only once the command runs
    from mfsmc_jax.outputs.sensitivity import write_outputs

    n_devices = local_devices(args)
    out = output_dir(args.out)
    d = len(sens.parameters)
    print(
        f"sensitivity of {sens.controller}: {d} uncertain parameter(s) and the noise, {sens.n} rows x "
        f"{d + 3} = {sens.n_flights} of --budget {sens.budget} flights, metrics {', '.join(sens.metrics)}",
        file=sys.stderr,
        flush=True,
    )
    enable_compilation_cache()
    import jax

    device = f"{n_devices} x {jax.local_devices()[0].device_kind} ({jax.default_backend()})"
    result = engine.run(
        sens,
        out,
        resume=args.resume,
        n_devices=n_devices,
        chunk_size=args.chunk_size,
        device=device,
        progress=not args.quiet,
        failures=failures,
    )
    files = write_outputs(result, out, versions())
    if not result.complete:
        print(
            f"interrupted: {len(result.flights)} of {sens.n_flights} flights are saved in {out}; continue "
            f"with the same command and --resume",
            file=sys.stderr,
            flush=True,
        )
        if result.abandoned:  # a worker thread still runs its kernel: leave without waiting
            sys.stdout.flush()
            os._exit(EXIT_INTERRUPTED)
        return EXIT_INTERRUPTED
    print(engine.summary(result))
    print("wrote " + ", ".join(str(f) for f in files))
    return 0
