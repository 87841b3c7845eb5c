"""``mfsmc-jax vehicles``: the shipped vehicles, their key constants and sources."""

from __future__ import annotations

import argparse


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "vehicles",
        help="list the shipped vehicles (vehicle = NAME in a scenario) with their key constants and sources",
        description='List the vehicles a scenario can name with vehicle = "NAME" (or --set vehicle=NAME): '
        "each file's key constants and where every constant comes from. A vehicle file of your own is "
        "named by its path (docs/vehicles.md).",
    )
    p.add_argument("names", nargs="*", metavar="NAME", help="only these vehicles (a name or a file path)")
    p.add_argument(
        "--sources", action="store_true", help="print every constant's source, not only the summary"
    )
    p.set_defaults(run=run)


def _show(value) -> str:
    if isinstance(value, tuple):
        return ", ".join(_show(v) for v in value)
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def run(args: argparse.Namespace) -> int:
    from mfsmc_jax.vehicles import key_constants, load_vehicle, shipped, vehicle_names

    names = args.names or list(vehicle_names())
    files = shipped()
    for i, name in enumerate(names):
        v = load_vehicle(name)
        if i:
            print()
        where = "shipped" if name in files else v.path
        print(f"{v.name}  ({where}): {v.description}")
        for key, value in key_constants(v).items():
            print(f"  {key:32s} {_show(value)}")
        sources = (
            v.sources if args.sources else {k: s for k, s in v.sources.items() if k.startswith("plant.")}
        )
        print("  sources:" if args.sources else "  sources of the plant (all: --sources):")
        for key, text in sources.items():
            print(f"    {key:24s} {text}")
    return 0
