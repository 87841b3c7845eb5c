"""What the commands share: the parser that raises, value types, the scenario arguments, the
output folder, the progress log, and the engine options (``--engine``, ``--scheduler``,
``--workers``, ``--devices``).

Nothing here imports JAX, pandas or matplotlib at module level: ``--help`` stays fast.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mfsmc_jax.config import ConfigError, load_scenario, validate_value
from mfsmc_jax.streams import MAX_FLIGHT_ID, MAX_SEED

if TYPE_CHECKING:
    from mfsmc_jax.params import Params, SimConfig

EXIT_USAGE = 2
EXIT_UNTRUSTED = 3  # a result was written, with the reasons not to trust it (estimate)
EXIT_INTERRUPTED = 130


class UsageError(Exception):
    """A bad command line (unknown option, missing value ...)."""


class Parser(argparse.ArgumentParser):
    """An ArgumentParser that raises :class:`UsageError` instead of printing usage and exiting."""

    def error(self, message: str):
        raise UsageError(f"{self.prog}: {message}")


def seed(text: str) -> int:
    """An argparse type: an integer seed in ``[0, MAX_SEED]``."""
    value = int(text) if text.lstrip("-").isdigit() else -1
    if not 0 <= value <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"{text!r}: allowed: an integer in [0, {MAX_SEED}]")
    return value


def flight_id(text: str) -> int:
    """An argparse type: a flight id in ``[0, MAX_FLIGHT_ID]``."""
    value = int(text) if text.isdigit() else -1
    if not 0 <= value <= MAX_FLIGHT_ID:
        raise argparse.ArgumentTypeError(f"{text!r}: allowed: an integer in [0, {MAX_FLIGHT_ID}]")
    return value


def positive_int(text: str) -> int:
    """An argparse type: an integer >= 1."""
    value = int(text) if text.isdigit() else 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: allowed: an integer >= 1")
    return value


# --------------------------------------------------------------------------------------------
# Scenario arguments


def scenario_arguments() -> argparse.ArgumentParser:
    """The parent parser of CONFIG, ``--controller`` and ``--set`` (a scenario's arguments)."""
    parent = Parser(add_help=False)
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


def add_overrides(p: argparse.ArgumentParser, help: str) -> None:
    """``--set KEY=VALUE ...`` (repeatable) into ``args.overrides``."""
    p.add_argument(
        "--set", dest="overrides", action="extend", nargs="+", default=[], metavar="KEY=VALUE", help=help
    )


def add_devices(p: argparse.ArgumentParser) -> None:
    """``--devices N``: the local engine's JAX devices."""
    p.add_argument(
        "--devices",
        type=positive_int,
        metavar="N",
        help="JAX devices to split each chunk over (default: one per CPU core, or all GPUs)",
    )


# --------------------------------------------------------------------------------------------
# Outputs and progress


def output_dir(text: str) -> Path:
    """The folder ``--out TEXT``, created if needed; ConfigError when it cannot be written."""
    folder = Path(text)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ConfigError(f"--out {text}: cannot create the folder ({e.strerror})") from None
    if not os.access(folder, os.W_OK):
        raise ConfigError(f"--out {text}: the folder is not writable")
    return folder


def progress_log(quiet: bool) -> Callable[[str], None] | None:
    """Progress lines on stderr, or None with ``--quiet``."""
    if quiet:
        return None
    return lambda line: print(line, file=sys.stderr, flush=True)


class PipeSafe:
    """A text stream (stdout, stderr) that survives its reader going away (``... | head -2``).

    On a broken pipe its file descriptor is pointed at ``/dev/null`` and the command carries on:
    it writes its files and saves its chunks though nobody reads its lines any more. Everything
    else is the wrapped stream's.
    """

    def __init__(self, stream):
        self.stream = stream

    def _lost_reader(self) -> None:
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, self.stream.fileno())  # what is still buffered now drains into /dev/null
        os.close(null)

    def write(self, text: str) -> int:
        try:
            return self.stream.write(text)
        except BrokenPipeError:
            self._lost_reader()
            return len(text)

    def flush(self) -> None:
        try:
            self.stream.flush()
        except BrokenPipeError:
            self._lost_reader()
            self.stream.flush()

    def __getattr__(self, name: str):
        return getattr(self.stream, name)


def pipe_safe_streams() -> Callable[[], None]:
    """Wrap ``sys.stdout`` and ``sys.stderr`` in :class:`PipeSafe` where they are real files;
    returns the function that puts the originals back."""
    saved = sys.stdout, sys.stderr
    for name in ("stdout", "stderr"):
        stream = getattr(sys, name)
        try:
            stream.fileno()
        except (AttributeError, OSError, ValueError):  # a test's capture, a closed stream
            continue
        setattr(sys, name, PipeSafe(stream))

    def restore() -> None:
        sys.stdout, sys.stderr = saved

    return restore


# --------------------------------------------------------------------------------------------
# Engine options


def add_engine_options(p: argparse.ArgumentParser, unit: str) -> None:
    """--engine, --scheduler and --workers: what flies the flights; ``unit``: what one Dask task
    carries (for the help)."""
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
        type=positive_int,
        metavar="N",
        help="with --engine dask: start a local cluster of N worker processes (default: one per CPU core)",
    )


def check_engine_options(args: argparse.Namespace, command: str) -> bool:
    """UsageError for engine options that do not fit together; True for --engine dask. On the
    local engine it also splits the CPU into --devices (before anything starts JAX's backend)."""
    from mfsmc_jax.engine import parallel  # JAX: only once a command runs

    dask = args.engine == "dask"
    if not dask:
        for option, value in (("--scheduler", args.scheduler), ("--workers", args.workers)):
            if value is not None:
                raise UsageError(
                    f"{command}: {option} {value}: allowed only with --engine dask (this is --engine local)"
                )
        parallel.use_cpu_devices(args.devices)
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


def open_engine(args: argparse.Namespace, dask: bool) -> tuple[Any, int]:
    """``(engine, n_devices)``: a DaskEngine (connected, or its local cluster started: before
    anything is written) and 1 device per worker, or None and the local devices."""
    if not dask:
        return None, local_devices(args)
    from mfsmc_jax.engine.cluster import DaskEngine  # distributed: only with --engine dask

    return DaskEngine(scheduler=args.scheduler, workers=args.workers), 1


def local_devices(args: argparse.Namespace) -> int:
    """The devices of the local engine: --devices, else every local JAX device."""
    import jax

    available = len(jax.local_devices())
    if args.devices and args.devices > available:
        raise ConfigError(f"--devices {args.devices}: only {available} JAX device(s) here")
    cores = os.cpu_count() or 1
    if args.devices and args.devices > cores and jax.default_backend() == "cpu":
        print(
            f"warning: --devices {args.devices} on {cores} CPU core(s): the devices share the cores, "
            f"so this is no faster than --devices {cores} and compiles {args.devices} kernels",
            file=sys.stderr,
        )
    return args.devices or available
