"""Claim (b): the input-based and the state-based MFSMC laws perform alike.

Reading: the paper's metric is the RMS of the true tracking errors (4.4). Both laws fly the
paper's conditions on the same noise (role ``mfsmc_pair``); the per-flight differences are paired
by flight id. "Very similar" in a DOF: the whole 95% CI of the paired relative difference
(mean(input - state) / mean of both laws' values) lies within ±:data:`SIMILAR_REL`; and the two
laws put a flight in the same stability class in at least :data:`AGREE_MIN` of the pairs. The
final errors are shown for information, not checked.

No figure.
"""

from __future__ import annotations

import math
from typing import cast

import numpy as np
import pandas as pd

from mfsmc_jax.analysis.stability import SEVERITY, status_counts
from mfsmc_jax.names import ANGLES, DOF_SYMBOL, DOFS
from mfsmc_jax.report.claim import (
    REPRODUCED,
    Check,
    Claim,
    ClaimResult,
    missing,
    verdict,
)
from mfsmc_jax.report.markdown import Section, frac, half, mark, num, sources
from mfsmc_jax.report.paper import ESTIMATED, MFSMC_LAWS
from mfsmc_jax.report.runs import Role, Run
from mfsmc_jax.report.statistics import mean_ci

SIMILAR_REL = 0.10  # "very similar": paired relative difference, whole 95% CI within +-10%
AGREE_MIN = 0.90  # the two laws give the same stability class in >= 90% of paired flights

CLAIM = Claim(
    "mfsmc_pair",
    "b",
    "Input-based and state-based MFSMC perform alike",
    "4.3, 4.4",
    "Both quantitatively and qualitatively, the simulated performance of the input-based "
    "MFSMC algorithm (Fig. 2) and the state-based MFSMC algorithm (Fig. 1) are very similar "
    "[...] the input-based MFSMC algorithm and the state-based MFSMC algorithm have been "
    "shown to provide nearly identical performance in simulation",
    "The paper's metric is the RMS of the true tracking errors (4.4). Both laws fly the "
    "paper's conditions on the same noise; the per-flight differences are paired.",
    f"'very similar' = the whole 95% CI of the paired relative difference inside "
    f"±{SIMILAR_REL:.0%}, and the same stability class in >= {AGREE_MIN:.0%} of paired flights",
)

ROLES = (Role("mfsmc_pair", "both MFSMC laws, paper conditions, paired noise", MFSMC_LAWS, (), ESTIMATED),)


def pair_table(run: Run, a: str, b: str) -> pd.DataFrame:
    """Flights of laws a and b side by side, by flight id (suffixes _a, _b)."""
    return run.law(a).merge(run.law(b), on="flight", suffixes=("_a", "_b"))


def evaluate(runs: dict[str, Run]) -> ClaimResult:
    claim = CLAIM
    run = runs.get("mfsmc_pair")
    if run is None:
        return missing(claim, "mfsmc_pair")
    s, x = Section(), Section()
    pairs = pair_table(run, "mfsmc_input", "mfsmc_state")
    both = cast(pd.DataFrame, pairs[~pairs["diverged_a"].astype(bool) & ~pairs["diverged_b"].astype(bool)])
    s.text(
        f"Data: {sources([run])}; {len(pairs)} flight ids flown by both laws on the same noise; "
        f"{len(both)} pairs in which neither diverged enter the differences ({len(pairs) - len(both)} "
        f"of {len(pairs)} pairs, {(len(pairs) - len(both)) / max(len(pairs), 1):.1%}, have a diverged "
        f"flight and are left out). Relative difference "
        f"= mean(input - state) / mean of both laws' values."
    )
    rows, checks = [], []
    for metric in [f"rms_{d}" for d in DOFS] + [f"final_{a}" for a in ANGLES]:
        va, vb = (
            cast(pd.Series, both[f"{metric}_a"]).to_numpy(),
            cast(pd.Series, both[f"{metric}_b"]).to_numpy(),
        )
        d = mean_ci(va - vb)
        scale = float(np.mean(np.abs(va) + np.abs(vb)) / 2) if len(va) else math.nan
        rel, rel_h = d.mean / scale, d.half / scale
        ok = (
            bool(abs(rel) + rel_h <= SIMILAR_REL) if metric.startswith("rms") and np.isfinite(rel_h) else None
        )
        rows.append(
            [
                metric,
                num(mean_ci(va).mean),
                num(mean_ci(vb).mean),
                num(d.mean),
                half(d),
                num(100 * rel, 3),
                num(100 * rel_h, 2),
                mark(ok) if metric.startswith("rms") else "(info)",
            ]
        )
        if metric.startswith("rms"):
            dof = metric[4:]
            checks.append(
                Check(
                    f"RMS {DOF_SYMBOL[dof]}: paired relative difference {num(100 * rel, 3)}% ± "
                    f"{num(100 * rel_h, 2)}% lies within ±{SIMILAR_REL:.0%}",
                    ok,
                )
            )
    s.table(
        "b1",
        "input-based minus state-based MFSMC, paired by flight id (mean and 95% CI "
        f"half-width; 'similar': the whole CI of the relative difference within ±{SIMILAR_REL:.0%})",
        ["metric", "input mean", "state mean", "difference", "±", "relative [%]", "± [%]", "similar"],
        rows,
    )
    same = int(cast(pd.Series, pairs["status_a"] == pairs["status_b"]).sum())
    ca, cb = status_counts(pairs["status_a"]), status_counts(pairs["status_b"])
    s.table(
        "b2",
        "stability classes of the two laws on the same flights",
        ["law", "stable", "marginal", "unstable"],
        [["mfsmc_input"] + [ca[k] for k in SEVERITY], ["mfsmc_state"] + [cb[k] for k in SEVERITY]],
    )
    checks.append(
        Check(
            f"the two laws put a flight in the same stability class in {frac(same, len(pairs))} "
            f"of the pairs (>= {AGREE_MIN:.0%})",
            bool(same >= AGREE_MIN * len(pairs)) if len(pairs) else None,
        )
    )
    rels = [abs(float(r[5])) for r in rows[:4] if r[5] != "n/a"]
    key = (
        f"largest paired RMS difference {num(max(rels), 2)}%; same class in {same}/{len(pairs)}"
        if rels
        else ""
    )
    x.text(
        "Why the two are so close here: with u(k-1) and u(k-2) taken from the controllers' "
        "actuator model (the paper's 4.2), the state-based law reduces to "
        "u = û - b̂⁻¹(S' + (K - φ')·sat) and the input-based one adds only the extrapolation "
        "û(t_k) - û(t_k-1), one 2.5 ms step of a 0.3 s lag (mfsmc_jax/controllers/mfsmc.py). "
        "The agreement is therefore largely structural in this reading of Eqs. 6-14."
    )
    if verdict(checks) != REPRODUCED:
        x.text(
            "Modelling choices that separate the two laws: the input-based law's "
            "2u(k-1) - u(k-2) extrapolation of the estimated applied input (actuator model "
            "τ̂ = 0.3 s against the plant's 0.25 s), against the state-based law's f̂ from the "
            "estimated accelerations; and the boundary-layer form (SimConfig.boundary_layer)."
        )
    return ClaimResult(claim, checks, s.blocks, x.blocks, [run], key)


figure = None
