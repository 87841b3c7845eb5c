"""Command line interface: ``mfsmc-jax simulate [CONFIG.toml] [--set key=value ...] ...``.

Parse, validate, build, run. Each command is a module with an ``add_parser`` function that sets
its ``run`` callable: :mod:`.simulate`, :mod:`.sweep`, :mod:`.plot`, :mod:`.report`,
:mod:`.margin`, :mod:`.search` (``tune`` and ``falsify``, one command path),
:mod:`.estimate`, :mod:`.sensitivity` and :mod:`.vehicles`; what they share
is in :mod:`.options`. The scenario arguments (CONFIG, ``--controller``, ``--set``) are a shared
parent parser. User mistakes (a :class:`~mfsmc_jax.config.ConfigError`, bad arguments) print
``error: <message>`` on stderr and exit with status 2, without a traceback; Ctrl-C exits with 130.

Importing this package imports neither JAX nor pandas nor matplotlib: the command modules import
them when a command runs. The commands turn on JAX's persistent compilation cache
(:func:`mfsmc_jax.runtime.enable_compilation_cache`), so running the same static configuration
again does not recompile.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from mfsmc_jax.cli import estimate, margin, plot, report, search, sensitivity, simulate, sweep, vehicles
from mfsmc_jax.cli.options import (
    EXIT_INTERRUPTED,
    EXIT_USAGE,
    MAX_SEED,
    Parser,
    UsageError,
    pipe_safe_streams,
    scenario_arguments,
    scenario_from_args,
)
from mfsmc_jax.cli.simulate import (
    CELL_WIDTH,
    LABEL_WIDTH,
    SCALAR_LABELS,
    TABLE_BLOCKS,
    format_compare,
    format_metrics,
    metric_rows,
)
from mfsmc_jax.config import ConfigError

__all__ = [
    "CELL_WIDTH",
    "EXIT_INTERRUPTED",
    "EXIT_USAGE",
    "LABEL_WIDTH",
    "MAX_SEED",
    "SCALAR_LABELS",
    "TABLE_BLOCKS",
    "UsageError",
    "build_parser",
    "format_compare",
    "format_metrics",
    "main",
    "metric_rows",
    "scenario_from_args",
]


def build_parser() -> argparse.ArgumentParser:
    """The ``mfsmc-jax`` parser with every command."""
    parser = Parser(
        prog="mfsmc-jax",
        description="Closed-loop quadrotor simulation: model-free sliding mode control vs PID.",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    simulate.add_parser(subparsers, scenario_arguments())
    sweep.add_parser(subparsers)
    plot.add_parser(subparsers)
    report.add_parser(subparsers)
    margin.add_parser(subparsers)
    search.add_tune(subparsers)
    search.add_falsify(subparsers)
    estimate.add_parser(subparsers)
    sensitivity.add_parser(subparsers)
    vehicles.add_parser(subparsers)
    for command in subparsers.choices.values():  # every command loads plugin laws the same way
        command.add_argument(
            "--plugin",
            dest="plugins",
            action="append",
            default=[],
            metavar="MODULE",
            help="load the control laws of MODULE (an importable name, a .py file or an entry point of "
            "mfsmc_jax.laws; as the scenario key plugins = [...]; repeatable)",
        )
    return parser


def load_plugin_options(args: argparse.Namespace) -> None:
    """Import ``--plugin`` modules (so that ``--controller NAME`` knows their laws) and add them
    to the scenario's ``plugins`` through ``--set`` (so that manifests record them)."""
    if not getattr(args, "plugins", None):
        return
    import json

    from mfsmc_jax.config import scenario as cfgmod
    from mfsmc_jax.controllers import plugins

    specs = [plugins.canonical(s) for s in args.plugins]
    cfgmod.load_plugins(specs)
    if getattr(args, "command", None) == "sweep" and args.resume and args.config is None:
        return  # the folder's manifest names the plugins it was started with
    if hasattr(args, "overrides"):
        args.overrides = [f"{cfgmod.PLUGINS_KEY}={json.dumps(specs)}", *args.overrides]


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    parser = build_parser()
    args = None
    restore = pipe_safe_streams()  # `mfsmc-jax ... | head -2` still writes its files
    try:
        args = parser.parse_args(argv)
        load_plugin_options(args)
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
        return EXIT_INTERRUPTED
    except SystemExit as e:  # --help, --version
        return e.code if isinstance(e.code, int) else 0
    finally:
        restore()
