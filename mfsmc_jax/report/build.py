"""Building the report: read the folders, evaluate every claim of the registry, draw its figure,
render the Markdown (:mod:`mfsmc_jax.report.markdown`) and write it."""

from __future__ import annotations

import dataclasses
import shlex
from collections.abc import Sequence
from pathlib import Path

from mfsmc_jax.report import claims as registry
from mfsmc_jax.report import robustness
from mfsmc_jax.report.claim import ClaimResult
from mfsmc_jax.report.markdown import render
from mfsmc_jax.report.runs import Run, load_runs, missing_command, sweep_command


@dataclasses.dataclass
class Report:
    markdown: str
    claims: list[ClaimResult]
    runs: dict[str, Run]
    figures: dict[str, Path]
    make_missing: dict[str, str] = dataclasses.field(default_factory=dict)  # role -> its command
    robustness: list = dataclasses.field(default_factory=list)  # robustness.ClaimRobustness

    @property
    def missing(self) -> list:
        """The Roles of every sweep the claims read that was not given, in report order."""
        return [r for c in self.claims for r in c.missing]


def default_figure_dir(out: Path) -> Path:
    return out.parent / "img" / "report"


def figures(results: Sequence[ClaimResult], folder: Path) -> dict[str, Path]:
    """Write each claim's figure into ``folder``; claim key -> PNG path (claims without one are
    left out). ``results`` are in the order of :data:`mfsmc_jax.report.claims.MODULES`."""
    folder.mkdir(parents=True, exist_ok=True)
    out: dict[str, Path] = {}
    for module, result in zip(registry.MODULES, results):
        path = module.figure(result, folder) if module.figure is not None else None
        if path is not None:
            out[result.claim.key] = path
    return out


def report_command(runs: dict[str, Run], out: str | Path | None, figure_dir: str | Path | None) -> str:
    """The ``mfsmc-jax report`` line that regenerates this report."""
    out_path = Path(out) if out is not None else None
    rep = ["mfsmc-jax", "report", *[r.label for r in runs.values()]]
    if out_path is not None:
        rep += ["--out", str(out)]
    if figure_dir is None:
        rep += ["--no-figures"]
    elif out_path is None or Path(figure_dir) != default_figure_dir(out_path):
        rep += ["--figures", str(figure_dir)]
    return " ".join(shlex.quote(c) for c in rep)


def build_report(
    dirs: Sequence[str | Path],
    out: str | Path | None = None,
    figure_dir: str | Path | None = None,
    sweep_dirs: Sequence[str | Path] = ("sweeps/paper", "sweeps/paper/tune", "sweeps/paper/robust"),
) -> Report:
    """Read the results folders and build the report (writes figures when ``figure_dir``)."""
    runs = load_runs(dirs, robustness.all_roles())
    results = [m.evaluate(runs) for m in registry.MODULES]
    for module, result in zip(registry.MODULES, results):
        result.missing = [r for r in module.ROLES if r.name not in runs]
    figs = figures(results, Path(figure_dir)) if figure_dir is not None else {}
    cmds = [sweep_command(r, [Path(d) for d in sweep_dirs]) for r in runs.values()]
    cmds.append(report_command(runs, out, figure_dir))
    base = Path(out).parent if out is not None else Path(".")
    dirs_ = [Path(d) for d in sweep_dirs]
    make = {r.name: missing_command(r, dirs_) for c in results for r in c.missing}
    robust = robustness.evaluate(runs)
    rob_runs = [r for name, r in runs.items() if name in robustness.ROLES]
    markdown = render(
        results,
        runs,
        figs,
        cmds,
        registry.tolerances(),
        base,
        make,
        columns=[("across the unknowns", robustness.summary_cells(robust))],
        sections=[("How robust are these conclusions", robustness.render(robust, results, runs), rob_runs)],
    )
    return Report(markdown, results, runs, figs, make, robust)


def write_report(
    dirs: Sequence[str | Path], out: str | Path, figure_dir: str | Path | None | bool = True
) -> Report:
    """Build the report and write it to ``out``; figures into ``figure_dir`` (True: the default
    ``<out folder>/img/report``; None or False: none)."""
    out = Path(out)
    if figure_dir is True:
        figure_dir = default_figure_dir(out)
    elif figure_dir is False:
        figure_dir = None
    rep = build_report(dirs, out, figure_dir)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(rep.markdown, encoding="utf-8")
    return rep
