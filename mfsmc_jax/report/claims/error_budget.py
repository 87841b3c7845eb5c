"""Claim (f) restated with a fair comparison, and each law's error budget.

Claim (f) (:mod:`.pid_vs_mfsmc`) compares every law on the estimate as it is. Roll and pitch of
a law that steers the ESTIMATE onto the reference carry the estimator's drag-lag distortion
(docs/model.md §4), and how much depends on the law. The reference filter
(``reference_filter = "estimator"``, docs/model.md §5.1) removes that distortion for any law, so
the fair comparison gives every law the option.

Data: three sweeps of the default flight over the same flights (seeds and noise), every law:
``error_budget`` (the estimator as is), ``error_budget:filter`` (with the reference filter) and
``error_budget:true`` (perfect feedback, ``feedback = "true"``). Claim (f)'s own flights are these
(``sweeps/paper/error_budget*.toml`` use its seeds).

Error budget, per law and DOF (means over the flights that did not diverge in the sweep read;
:func:`budget`): ``control`` = RMS true error with perfect feedback (the law itself);
``estimator`` = RMS with the reference filter minus ``control`` (what the estimate costs once its
known distortion is compensated); ``distortion`` = RMS as is minus RMS with the filter (what the
filter removes); their sum is the RMS as is. Beside them, ``rms_obs``: the RMS of the estimate's
own error (estimate minus true state) in the as-is flights. Increments of RMS, not an orthogonal
split of the mean square: a negative increment means the filter (or the estimator) lowers the
error, and is drawn as such.

Reading (the rule fixed before the data): for each MFSMC law and DOF, its configuration (as is,
or with the filter) with the lower mean RMS against PID's with the lower mean RMS, over the
flight ids where neither diverged: the upper bound of the 95% paired bootstrap interval of the
ratio of means at most :data:`~.pid_vs_mfsmc.APPROACH_RATIO` ("approach or exceed"), and the law
diverging in at most :data:`~.pid_vs_mfsmc.DIVERGED_MAX` of its flights in that configuration.
The same ratios with both laws as is (claim (f)'s) and both with the filter are shown beside.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import cast

import numpy as np
import pandas as pd

from mfsmc_jax.names import DOF_SYMBOL, DOF_UNIT, DOFS
from mfsmc_jax.report.claim import Check, Claim, ClaimResult, missing
from mfsmc_jax.report.claims.pid_vs_mfsmc import APPROACH_RATIO, DIVERGED_MAX
from mfsmc_jax.report.markdown import Section, mark, num, sources
from mfsmc_jax.report.paper import ESTIMATED, MFSMC_LAWS
from mfsmc_jax.report.plotting import new_figure, save
from mfsmc_jax.report.runs import Role, Run, not_diverged
from mfsmc_jax.report.statistics import ratio_ci

CLAIM = Claim(
    "error_budget",
    "f′",
    "Claim (f) with a fair comparison (every law with and without the reference filter); each law's error budget",
    "4.4",
    "Simulations have indicated that with improved state estimation and guidance algorithms, the "
    "performance of a MFSMC flight controller can approach or exceed that of a PID-based flight "
    "controller without the tedious tuning process.",
    "As claim (f), but each law flies in its better configuration per DOF: the estimate as is, or "
    'with the reference filter (reference_filter = "estimator", the same option for every law). '
    "For each MFSMC law and DOF the upper 95% bound of MFSMC/PID mean RMS is at most "
    f"{APPROACH_RATIO:g} and the law diverges in at most {DIVERGED_MAX:.0%} of its flights.",
)

AS_IS, FILTERED, TRUE = "as is", "filter", "perfect feedback"
LAWS = ("pid", "mfsmc_input", "mfsmc_state", "smc", "hosm")
ROLES = (
    Role(
        "error_budget",
        "every law on the default flight, the estimate as is",
        LAWS,
        (),
        ESTIMATED,
        hover=False,
    ),
    Role(
        "error_budget:filter",
        "every law on the same flights with the reference filter",
        LAWS,
        (),
        (("feedback", "estimated"), ("reference_filter", "estimator")),
        hover=False,
    ),
    Role(
        "error_budget:true",
        "every law on the same flights with perfect feedback",
        LAWS,
        (),
        (("feedback", "true"), ("reference_filter", "none")),
        hover=False,
    ),
)
CONFIGS = ((AS_IS, "error_budget"), (FILTERED, "error_budget:filter"), (TRUE, "error_budget:true"))
PARTS = ("control", "estimator", "distortion")  # the stacked increments, bottom to top


def budget(as_is: pd.DataFrame, filtered: pd.DataFrame, true: pd.DataFrame) -> dict[str, dict[str, float]]:
    """One law's error budget: dof -> {control, estimator, distortion, total, obs} (module
    docstring), from its three tables (mean RMS over each table's flights that did not
    diverge); ``total`` = RMS as is = control + estimator + distortion, ``obs`` = mean
    ``rms_obs_<dof>`` as is."""
    means = {}
    for name, t in ((AS_IS, as_is), (FILTERED, filtered), (TRUE, true)):
        ok = not_diverged(t)
        means[name] = {d: _mean(ok, f"rms_{d}") for d in DOFS}
        if name == AS_IS:
            means["obs"] = {d: _mean(ok, f"rms_obs_{d}") for d in DOFS}
    out = {}
    for d in DOFS:
        a, f, c = means[AS_IS][d], means[FILTERED][d], means[TRUE][d]
        out[d] = {"control": c, "estimator": f - c, "distortion": a - f, "total": a, "obs": means["obs"][d]}
    return out


def _mean(t: pd.DataFrame, column: str) -> float:
    return float(np.mean(t[column].to_numpy(dtype=np.float64))) if len(t) else math.nan


def _paired(a: pd.DataFrame, b: pd.DataFrame, d: str):
    """(pairs, ratio, lo, hi) of mean RMS a / b over the flight ids where neither diverged."""
    pr = a.merge(b, on="flight", suffixes=("_a", "_b"))
    pr = pr[~pr["diverged_a"].astype(bool) & ~pr["diverged_b"].astype(bool)]
    return (len(pr), *ratio_ci(pr[f"rms_{d}_a"], pr[f"rms_{d}_b"]))


def _better(tables: dict[str, pd.DataFrame], d: str) -> str:
    """The configuration (as is or filter) with the lower mean RMS in ``d``."""
    m = {c: _mean(not_diverged(tables[c]), f"rms_{d}") for c in (AS_IS, FILTERED)}
    return FILTERED if m[FILTERED] < m[AS_IS] else AS_IS


def evaluate(runs: dict[str, Run]) -> ClaimResult:
    claim = CLAIM
    if "error_budget" not in runs:
        return missing(claim, "error_budget")
    given = {name: runs[role] for name, role in CONFIGS if role in runs}
    s, x = Section(), Section()
    laws = [law for law in LAWS if all(law in r.laws() for r in given.values())]
    tables = {law: {c: r.law(law) for c, r in given.items()} for law in laws}
    seeds = {(r.sweep.seed, r.sweep.seeds) for r in given.values()}
    s.text(
        f"Data: {sources(list(given.values()))}; the default flight, every law on the same flights"
        f"{'' if len(seeds) == 1 else ' (WARNING: the sweeps have different seeds)'}. RMS of the "
        "true tracking errors over the whole flight, means over the flights that did not diverge."
    )
    budgets: dict[str, dict] = {}
    if len(given) == 3:
        rows = []
        for law in laws:
            t = tables[law]
            b = budgets[law] = budget(t[AS_IS], t[FILTERED], t[TRUE])
            for d in DOFS:
                v = b[d]
                rows.append(
                    [
                        law,
                        DOF_SYMBOL[d],
                        *(num(v[k], 3) for k in ("control", "estimator", "distortion", "total", "obs")),
                    ]
                )
        s.table(
            "f′1",
            "error budget of the RMS true error per law and DOF: perfect feedback (control), + the "
            "estimator with the reference filter (estimator), + what the filter removes "
            "(distortion) = the estimate as is (total); and the RMS of the estimate's own error "
            "(estimate - true, as is)",
            ["law", "DOF", "control", "+ estimator", "+ distortion", "= as is", "estimate - true"],
            rows,
        )
    checks, ratio_rows, verdict_by = [], [], {}
    mfsmc = [law for law in MFSMC_LAWS if law in laws]
    if FILTERED in given and "pid" in laws:
        pid = tables["pid"]
        for law in mfsmc:
            m = tables[law]
            for d in DOFS:
                bp, bm = _better(pid, d), _better(m, d)
                n, r, lo, hi = _paired(m[bm], pid[bp], d)
                ok = bool(np.isfinite(hi) and hi <= APPROACH_RATIO) if n > 1 else None
                div = float(cast(pd.Series, m[bm]["diverged"]).astype(bool).mean())
                ok = None if ok is None else (ok and div <= DIVERGED_MAX)
                verdict_by[(law, d)] = ok
                both = {c: _paired(m[c], pid[c], d) for c in (AS_IS, FILTERED)}
                checks.append(
                    Check(
                        f"{law} RMS {DOF_SYMBOL[d]} ({bm}) / PID ({bp}): {num(r, 3)} [{num(lo, 3)}, "
                        f"{num(hi, 3)}], diverged {div:.1%} (upper bound <= {APPROACH_RATIO:g}, "
                        f"diverged <= {DIVERGED_MAX:.0%})",
                        ok,
                    )
                )
                ratio_rows.append(
                    [
                        law,
                        DOF_SYMBOL[d],
                        *(f"{num(both[c][1], 3)} [{num(both[c][2], 3)}, {num(both[c][3], 3)}]" for c in both),
                        f"{bm} / {bp}",
                        f"{num(r, 3)} [{num(lo, 3)}, {num(hi, 3)}]",
                        mark(ok),
                    ]
                )
        s.table(
            "f′2",
            "ratio of mean RMS errors MFSMC / PID over paired flights, 95% bootstrap interval: both "
            "as is (claim (f)'s comparison), both with the reference filter, and each in its better "
            f"configuration (the verdict; 'approaches or exceeds': upper bound <= {APPROACH_RATIO:g})",
            [
                "law",
                "DOF",
                "both as is",
                "both filtered",
                "better configurations",
                "ratio",
                "approaches or exceeds",
            ],
            ratio_rows,
        )
        lines = []
        for d in DOFS:
            says = [
                f"{law} {'yes' if verdict_by[(law, d)] else 'no' if verdict_by[(law, d)] is False else 'n/a'}"
                for law in mfsmc
            ]
            lines.append(f"{DOF_SYMBOL[d]}: " + ", ".join(says))
        s.text('Does "MFSMC can approach or exceed PID" hold with the fair comparison, per DOF?')
        s.bullets(lines)
    x.text(
        "The reference filter is the estimator's nominal model (complementary filter with the drag "
        "lag at the nominal drag model.kt = 0.25 kg/s); with the plant's drag off that value it "
        "compensates only in part (docs/model.md §5.1 has its robustness to plant.kt). The PID is "
        "the package default (loop-shaped on the loop it closes)."
    )
    key = ""
    if verdict_by:
        held = [f"{law} {DOF_SYMBOL[d]}" for (law, d), ok in verdict_by.items() if ok is False]
        key = "approach or exceed PID, fair: " + ("all DOFs" if not held else "not in " + ", ".join(held))
    used = list(given.values())
    return ClaimResult(claim, checks, s.blocks, x.blocks, used, key, data={"budgets": budgets, "laws": laws})


def figure(result: ClaimResult, folder: Path) -> Path | None:
    """Per DOF, one stacked bar per law: control, + estimator, + distortion (a negative increment
    goes down from the top of the one below); a diamond at the estimate's own RMS error."""
    budgets = result.data.get("budgets")
    if not budgets:
        return None
    laws = result.data["laws"]
    colours = {"control": "#4c72b0", "estimator": "#dd8452", "distortion": "#c44e52"}
    fig = new_figure(7.6, 2.6)
    axes = fig.subplots(1, 4)
    for ax, d in zip(axes, DOFS):
        for i, law in enumerate(laws):
            b, base = budgets[law][d], 0.0
            for part in PARTS:
                v = b[part]
                if not np.isfinite(v):
                    continue
                ax.bar(
                    i,
                    v,
                    bottom=base,
                    color=colours[part],
                    label=part if i == 0 else None,
                    hatch="//" if v < 0 else None,
                    edgecolor="k",
                    linewidth=0.3,
                )
                base += v
            ax.plot(i, b["obs"], "kD", ms=3, label="estimate - true" if i == 0 else None)
        ax.set_xticks(range(len(laws)), laws, rotation=60, fontsize=6)
        ax.tick_params(labelsize=7)
        ax.set_title(f"RMS {DOF_SYMBOL[d]} [{DOF_UNIT[d]}]", fontsize=8)
        ax.grid(alpha=0.3, axis="y")
    axes[0].legend(fontsize=5)
    return save(fig, folder, CLAIM.key)
