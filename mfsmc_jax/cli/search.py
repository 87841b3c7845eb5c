"""``mfsmc-jax tune`` and ``mfsmc-jax falsify``: the two CMA-ES searches over a sweep config's
flights, one command path (:func:`run_search`) parameterised by a :class:`Search`: what it
loads, announces, flies (:mod:`mfsmc_jax.engine.tune` or :mod:`mfsmc_jax.engine.falsify`) and
writes (:mod:`mfsmc_jax.outputs.tune` or :mod:`mfsmc_jax.outputs.falsify`)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mfsmc_jax.cli.options import (
    EXIT_INTERRUPTED,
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


@dataclass(frozen=True)
class Search:
    """What differs between tune and falsify; every callable imports its engine when called.

    Attributes:
        command: ``"tune"`` or ``"falsify"``.
        load: the validated config of the command line, ``load(args)`` (starts no JAX backend).
        check_out_dir: ConfigError unless ``--out`` is new or empty, ``check_out_dir(path)``.
        announce: the line said on stderr before the first generation, ``announce(config)``.
        warns_final_window: say :func:`~mfsmc_jax.engine.sweep.final_window_warning` first.
        engine: the engine module (``run``, ``summary``).
        found_nothing: ``found_nothing(run)``: no generation finished, nothing to write.
        write: ``write(run, out, versions, args, device) -> files``.
        kept: what the files hold after a Ctrl-C, for the message.
    """

    command: str
    load: Callable[[argparse.Namespace], Any]
    check_out_dir: Callable[[str], None]
    announce: Callable[[Any], str]
    warns_final_window: bool
    engine: Callable[[], Any]
    found_nothing: Callable[[Any], bool]
    write: Callable[[Any, Path, dict[str, str], argparse.Namespace, str | None], list[Path]]
    kept: str


def run_search(args: argparse.Namespace, search: Search) -> int:
    """The command line of a search: validate, open the engine, run, write, report."""
    from mfsmc_jax.engine.folders import refuse_other_kind

    refuse_other_kind(args.out, search.command)  # another command's folder: not a byte changes
    # Validation starts no JAX backend: every mistake is reported before the devices are set up.
    job = search.load(args)
    search.check_out_dir(args.out)
    engine = search.engine()
    cluster, n_devices = open_engine(args, check_engine_options(args, search.command))
    if search.warns_final_window:
        from mfsmc_jax.engine.sweep import final_window_warning

        warning = final_window_warning(job.sweep)
        if warning:
            print(warning, file=sys.stderr)
    out = output_dir(args.out)
    log = progress_log(args.quiet)
    print(search.announce(job), file=sys.stderr, flush=True)
    enable_compilation_cache()
    device = cluster.describe() if cluster is not None else None
    try:
        run = engine.run(job, out, n_devices, log, threaded=True, engine=cluster)
    finally:
        if cluster is not None:
            cluster.close()
    if search.found_nothing(run):
        print(f"interrupted before the first generation finished: nothing written to {out}", file=sys.stderr)
        return EXIT_INTERRUPTED
    files = search.write(run, out, versions(), args, device)
    print(engine.summary(run))
    print("wrote " + ", ".join(str(f) for f in files))
    if run.result.interrupted:
        print(
            f"interrupted: the {run.result.generations} finished generation(s) are kept in "
            f"{out / 'history.parquet'} ({search.kept}); {search.command} has no --resume: run the "
            f"same command again with a new --out to restart the search",
            file=sys.stderr,
        )
        return EXIT_INTERRUPTED
    return 0


# --------------------------------------------------------------------------------------------
# The options


def _add_search_options(p: argparse.ArgumentParser, command: str, set_help: str) -> None:
    """The options tune and falsify share: the law, the output folder, the budget in flights, the
    optimiser's seed, devices, overrides, quiet, and the engine."""
    p.add_argument("--controller", required=True, metavar="NAME", help=f"the control law to {command}")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (new or empty)")
    p.add_argument(
        "--budget",
        type=positive_int,
        metavar="FLIGHTS",
        help="flights to spend, at least one generation (population x flights per candidate); "
        "default: 30 generations",
    )
    p.add_argument(
        "--seed",
        type=seed,
        default=0,
        help="seed of the optimiser's sampling (default 0); the flights' noise follows the config's sweep.seed",
    )
    add_devices(p)
    add_overrides(p, set_help)
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    add_engine_options(p, "worker's share of a generation")


# --------------------------------------------------------------------------------------------
# tune


def _load_tune(args: argparse.Namespace) -> Any:
    from mfsmc_jax.config import tune as tune_config

    return tune_config.load_tune(args.config, args.controller, args.budget, args.seed, args.overrides)


def _check_tune_out(out: str) -> None:
    from mfsmc_jax.config import tune as tune_config

    tune_config.check_out_dir(out)


def _announce_tune(tune: Any) -> str:
    return (
        f"tuning {tune.controller}: {len(tune.gains)} gain(s), population {tune.population}, "
        f"{tune.flights_per_candidate} flight(s) per candidate, {tune.generations} generation(s) "
        f"= {tune.generations * tune.flights_per_generation} of --budget {tune.budget} flights"
    )


def _tune_engine() -> Any:
    from mfsmc_jax.engine import tune

    return tune


def _write_tune(run: Any, out: Path, v: dict[str, str], args: argparse.Namespace, device: str | None):
    from mfsmc_jax.outputs import tune

    return tune.write_outputs(run, out, v, source=args.config, device=device)


TUNE = Search(
    command="tune",
    load=_load_tune,
    check_out_dir=_check_tune_out,
    announce=_announce_tune,
    warns_final_window=True,
    engine=_tune_engine,
    found_nothing=lambda run: run.result.generations == 0,
    write=_write_tune,
    kept="tuned.toml holds the best so far",
)


def add_tune(subparsers) -> None:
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
    p.set_defaults(run=lambda args: run_search(args, TUNE))


# --------------------------------------------------------------------------------------------
# falsify


def _load_falsify(args: argparse.Namespace) -> Any:
    from mfsmc_jax.config import falsify as falsify_config

    return falsify_config.load_falsify(args.config, args.controller, args.budget, args.seed, args.overrides)


def _check_falsify_out(out: str) -> None:
    from mfsmc_jax.config import falsify as falsify_config

    falsify_config.check_out_dir(out)


def _announce_falsify(f: Any) -> str:
    return (
        f"falsifying {f.controller}: {len(f.paths)} box axis/axes, objective {f.objective}, population "
        f"{f.population}, {f.flights_per_candidate} flight(s) per candidate, {f.generations} generation(s) "
        f"= {f.generations * f.flights_per_generation} of --budget {f.budget} flights"
        + (", stopping at the first unstable flight" if f.stop_at_unstable else "")
    )


def _falsify_engine() -> Any:
    from mfsmc_jax.engine import falsify

    return falsify


def _write_falsify(run: Any, out: Path, v: dict[str, str], args: argparse.Namespace, device: str | None):
    from mfsmc_jax.outputs import falsify

    return falsify.write_outputs(run, out, v)


FALSIFY = Search(
    command="falsify",
    load=_load_falsify,
    check_out_dir=_check_falsify_out,
    announce=_announce_falsify,
    warns_final_window=False,
    engine=_falsify_engine,
    found_nothing=lambda run: run.result.generations == 0 or run.evaluator.worst is None,
    write=_write_falsify,
    kept="worst.toml holds the worst flight so far",
)


def add_falsify(subparsers) -> None:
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
    p.set_defaults(run=lambda args: run_search(args, FALSIFY))
