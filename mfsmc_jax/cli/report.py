"""``mfsmc-jax report``: the paper's simulation claims, one by one, from sweep results folders."""

from __future__ import annotations

import argparse
import sys

from mfsmc_jax.cli.options import UsageError


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "report",
        help="the paper's simulation claims, one by one, from sweep results",
        description="Read sweep results folders (e.g. those of sweeps/paper/*.toml), recognise "
        "which claim of the paper each tests (the '# paper-claim: ROLE' line of DIR/sweep.toml, "
        "else the folder name), and write a Markdown report: per claim the paper's words, the "
        "measurements with 95% confidence intervals, checks and a verdict by a fixed rule "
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
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from mfsmc_jax import report  # pandas and matplotlib: only once the command runs

    if args.no_figures and args.figures:
        raise UsageError("report: --figures and --no-figures exclude each other")
    figures = False if args.no_figures else (args.figures or True)
    rep = report.write_report(args.dirs, args.out, figures)
    for c in rep.claims:
        print(f"({c.claim.letter}) {c.claim.title}: {c.shown_verdict}")
    if rep.missing:
        names = ", ".join(r.name for r in rep.missing)
        make = "".join(f"\n  {rep.make_missing[r.name]}" for r in rep.missing if r.name in rep.make_missing)
        print(
            f"warning: {len(rep.missing)} of the folders the claims read were not given ({names}); "
            f"verdicts resting on part of their inputs are marked. Make them with:{make}",
            file=sys.stderr,
        )
    extra = f" and {len(rep.figures)} figure(s)" if rep.figures else ""
    print(f"wrote {args.out}{extra}")
    return 0
