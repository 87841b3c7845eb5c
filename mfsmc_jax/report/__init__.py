"""The paper's simulation study, claim by claim: sweep results -> a Markdown report.

``mfsmc-jax report DIR... [--out FILE.md]`` reads sweep results folders (each with
``manifest.json`` and ``results.parquet``, as ``mfsmc-jax sweep --out DIR`` writes them),
recognises which claim of the paper each one tests, and writes one section per claim: what the
paper says (quoted, with its section), what the sweeps measured with 95% confidence intervals
over the noise seeds, a verdict decided by a fixed rule, and, where the numbers disagree with
the paper, which modelling choice could explain it, with the evidence of the explanation sweeps.
The shipped sweeps are ``sweeps/paper/*.toml``.

One home for each idea:

* :mod:`~mfsmc_jax.report.runs`: which claim a folder tests (its *role*, from the
  ``# paper-claim: ROLE`` line of ``DIR/sweep.toml``, else the folder name), reading and checking
  the folder, the stability classes recomputed with the sweep's thresholds;
* :mod:`~mfsmc_jax.report.statistics`: means with Student t intervals, Welch differences, Wilson
  fractions, paired bootstrap ratios (numbers only);
* :mod:`~mfsmc_jax.report.claim`: :class:`Claim`, :class:`Check`, :class:`ClaimResult` and the
  verdict rule (reproduced / partly / not reproduced / not evaluated);
* :mod:`~mfsmc_jax.report.paper`: the paper's conditions that several claims test at;
* :mod:`~mfsmc_jax.report.claims`: the registry, one module per claim (its words, the roles it
  reads, its tolerances, its evaluator and its figure);
* :mod:`~mfsmc_jax.report.markdown`: the only code that writes Markdown, including the renderer
  of the whole report; :mod:`~mfsmc_jax.report.plotting`: the figures' canvas;
* :mod:`~mfsmc_jax.report.build`: :func:`build_report` and :func:`write_report`.

The stability vocabulary (classes, the one group rule :func:`group_class` and its Wilson interval) is
:mod:`mfsmc_jax.analysis.stability`'s, the DOF names :mod:`mfsmc_jax.names`'s.
"""

from __future__ import annotations

from mfsmc_jax.analysis.stability import group_class, group_stability, status_counts
from mfsmc_jax.report.build import Report, build_report, write_report
from mfsmc_jax.report.claim import (
    NOT_EVALUATED,
    NOT_REPRODUCED,
    PARTLY,
    REPRODUCED,
    Check,
    Claim,
    ClaimResult,
    verdict,
)
from mfsmc_jax.report.claims import CLAIMS, ROLES
from mfsmc_jax.report.claims.mfsmc_pair import SIMILAR_REL
from mfsmc_jax.report.claims.pid_vs_mfsmc import APPROACH_RATIO
from mfsmc_jax.report.runs import Role, Run, identify, load_run, load_runs
from mfsmc_jax.report.statistics import Est, mean_ci, ratio_ci, welch_ci, wilson

__all__ = [
    "APPROACH_RATIO",
    "CLAIMS",
    "NOT_EVALUATED",
    "NOT_REPRODUCED",
    "PARTLY",
    "REPRODUCED",
    "ROLES",
    "SIMILAR_REL",
    "Check",
    "Claim",
    "ClaimResult",
    "Est",
    "Report",
    "Role",
    "Run",
    "build_report",
    "group_class",
    "group_stability",
    "identify",
    "load_run",
    "load_runs",
    "mean_ci",
    "ratio_ci",
    "status_counts",
    "verdict",
    "welch_ci",
    "wilson",
    "write_report",
]
