"""Claim (f): MFSMC can approach or exceed PID, in RMS tracking errors.

Reading: under the paper's conditions (role ``pid_vs_mfsmc``, every law on the same noise), the
mean RMS true tracking error of each MFSMC law is at most :data:`APPROACH_RATIO` times PID's (the
upper bound of the 95% paired bootstrap interval of the ratio of means, over the flight ids where
neither law diverged) in every controlled DOF, and the law diverges in at most
:data:`DIVERGED_MAX` of its flights. The same section's hardware observation (MFSMC better in
altitude, PID better in roll and pitch) is shown for comparison, not in the verdict.

Figure: the empirical distribution (ECDF) of each DOF's RMS error per law, from the evaluator's
values.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import cast

import numpy as np
import pandas as pd

from mfsmc_jax.names import DOF_SYMBOL, DOF_UNIT, DOFS
from mfsmc_jax.report.claim import Check, Claim, ClaimResult, missing
from mfsmc_jax.report.markdown import Section, frac, half, mark, num, sources
from mfsmc_jax.report.paper import ESTIMATED
from mfsmc_jax.report.plotting import new_figure, save
from mfsmc_jax.report.runs import Role, Run, not_diverged
from mfsmc_jax.report.statistics import mean_ci, ratio_ci

APPROACH_RATIO = 1.25  # "approach or exceed": upper CI of MFSMC/PID mean RMS <= 1.25
DIVERGED_MAX = 0.10  # a law must not diverge in more than 10% of its flights

CLAIM = Claim(
    "pid_vs_mfsmc",
    "f",
    "MFSMC can approach or exceed PID (RMS tracking errors)",
    "4.4",
    "Simulations have indicated that with improved state estimation and guidance "
    "algorithms, the performance of a MFSMC flight controller can approach or exceed that "
    "of a PID-based flight controller without the tedious tuning process.",
    "Under the paper's conditions, the mean RMS true tracking error of each MFSMC law is at "
    "most 25% above PID's (upper 95% bound of the ratio) in every controlled DOF. The same "
    "section's HARDWARE observation (MFSMC better in altitude, PID better in roll and pitch) "
    "is shown for comparison but is not part of the verdict.",
    f"'approach or exceed' = upper 95% bound of MFSMC/PID <= {APPROACH_RATIO:g}",
)

ROLES = (Role("pid_vs_mfsmc", "PID and both MFSMC laws, paper conditions", ("pid",), (), ESTIMATED),)


def evaluate(runs: dict[str, Run]) -> ClaimResult:
    claim = CLAIM
    run = runs.get("pid_vs_mfsmc")
    if run is None:
        return missing(claim, "pid_vs_mfsmc")
    s, x = Section(), Section()
    laws = run.laws()
    s.text(
        f"Data: {sources([run])}; the paper's conditions, every law on the same noise (flight "
        f"ids). RMS of the true tracking errors over the whole flight; the flights that did not "
        f"diverge."
    )
    rows, rms = [], {}
    for law in laws:
        t = run.law(law)
        ok = not_diverged(t)
        for d in DOFS:
            v = ok[f"rms_{d}"].to_numpy()
            rms[(law, d)] = v
            e = mean_ci(v)
            q = np.percentile(v, [5, 50, 95]) if len(v) else [math.nan] * 3
            rows.append(
                [
                    law,
                    DOF_SYMBOL[d],
                    f"{len(ok)}/{len(t)}",
                    num(e.mean),
                    half(e),
                    num(q[1]),
                    num(q[0]),
                    num(q[2]),
                ]
            )
    s.table(
        "f1",
        "RMS true tracking error per law (mean, 95% CI half-width, median, 5th and 95th percentiles)",
        ["law", "DOF", "not diverged", "mean", "±", "median", "p5", "p95"],
        rows,
    )
    checks, rrows, ratios = [], [], {}
    pid = run.law("pid")
    for law in [l for l in laws if l != "pid"]:
        t = run.law(law)
        diverged = cast(pd.Series, t["diverged"]).astype(bool)
        fr = float(diverged.mean())
        checks.append(
            Check(
                f"{law} diverges in at most {DIVERGED_MAX:.0%} of the flights: "
                f"{frac(int(diverged.sum()), len(t))}",
                fr <= DIVERGED_MAX,
            )
        )
        pr = pid.merge(t, on="flight", suffixes=("_p", "_m"))
        pr = pr[~pr["diverged_p"].astype(bool) & ~pr["diverged_m"].astype(bool)]
        for d in DOFS:
            r, lo, hi = ratio_ci(pr[f"rms_{d}_m"], pr[f"rms_{d}_p"])
            ratios[(law, d)] = r
            ok = bool(np.isfinite(hi) and hi <= APPROACH_RATIO) if len(pr) > 1 else None
            rrows.append([law, DOF_SYMBOL[d], len(pr), num(r), num(lo), num(hi), mark(ok)])
            checks.append(
                Check(
                    f"{law} RMS {DOF_SYMBOL[d]} / PID: {num(r, 3)} [{num(lo, 3)}, {num(hi, 3)}] "
                    f"(upper bound <= {APPROACH_RATIO:g})",
                    ok,
                )
            )
    s.table(
        "f2",
        f"ratio of mean RMS errors MFSMC / PID over paired flights, 95% bootstrap interval "
        f"('approaches or exceeds': upper bound <= {APPROACH_RATIO:g})",
        ["law", "DOF", "pairs", "ratio", "CI low", "CI high", "approaches or exceeds"],
        rrows,
    )
    hw = []
    for law in [l for l in laws if l != "pid"]:
        if all((law, d) in ratios for d in ("z", "phi", "theta")):
            word = lambda d: "lower" if ratios[(law, d)] < 1 else "higher"  # noqa: E731
            same = ratios[(law, "z")] < 1 and ratios[(law, "phi")] > 1 and ratios[(law, "theta")] > 1
            hw.append(
                f"{law} has {word('z')} RMS z, {word('phi')} RMS φ and {word('theta')} RMS θ "
                f"than PID ({'the hardware pattern' if same else 'not the hardware pattern'})"
            )
    if hw:
        s.text(
            "For comparison only (not in the verdict): the paper's hardware flights (4.4) had MFSMC "
            "better in altitude and PID better in roll and pitch. Simulated here: " + "; ".join(hw) + "."
        )
    x.text(
        "Caveat: the PID gains are the package's pole-placement design (params.pid_design: all "
        "four closed-loop poles at -1/(4 τ̂) = -0.83 rad/s), not the paper's unpublished, "
        "hand-tuned gains; a faster PID would shrink its RMS errors, so the ratios measure this "
        "PID, not PID in general."
    )
    key = ", ".join(
        f"{DOF_SYMBOL[d]} {num(ratios[('mfsmc_state', d)], 2)}" for d in DOFS if ("mfsmc_state", d) in ratios
    )
    key = f"mfsmc_state/PID RMS ratio: {key}" if key else ""
    return ClaimResult(claim, checks, s.blocks, x.blocks, [run], key, data={"laws": laws, "rms": rms})


def figure(result: ClaimResult, folder: Path) -> Path | None:
    """ECDF of the RMS error of each DOF, one line per law (the flights that did not diverge)."""
    if "rms" not in result.data:
        return None
    from matplotlib.ticker import MaxNLocator

    laws, rms = result.data["laws"], result.data["rms"]
    fig = new_figure(7.6, 2.4)
    axes = fig.subplots(1, 4)
    for ax, dof in zip(axes, DOFS):
        for law in laws:
            v = np.sort(rms[(law, dof)])
            ax.step(v, np.arange(1, v.size + 1) / max(v.size, 1), where="post", label=law)
        ax.set_xlim(left=0)
        ax.xaxis.set_major_locator(MaxNLocator(3))
        ax.tick_params(labelsize=7)
        ax.set_xlabel(f"RMS {DOF_SYMBOL[dof]} [{DOF_UNIT[dof]}]", fontsize=8)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("ECDF")
    axes[0].legend(fontsize=6)
    return save(fig, folder, CLAIM.key)
