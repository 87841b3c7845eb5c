"""Claim (d): the sliding-surface slope λ: 1 works, 2 is marginal, larger is unstable.

Reading: under the paper's conditions (3 ms delay, datasheet noise, 0.01 rad/s bias), for each
MFSMC law, more than half of the flights at that λ are stable for λ = 1, marginal (bounded,
oscillating) for λ = 2 and unstable (diverged, growing or drifting) for every λ > 2, each at 95%
confidence: a check passes when the Wilson lower bound of that class's fraction is above 0.5
(:meth:`mfsmc_jax.analysis.stability.GroupStability.surely`), not on the point estimate alone.
The main sweeps are λ x input delay (role ``lambda:delay``) and λ x sensor noise
(``lambda:noise``); their flights at the paper's conditions are pooled for the checks (Table d1).
Table d2 maps the class (:func:`mfsmc_jax.analysis.stability.group_class`) per λ in every
condition swept, including the explanation sweeps without noise and bias (``lambda:ideal``) and
with perfect state feedback (``lambda:true``).

Figure: the fraction of stable flights against λ, per main sweep (rows), law (columns) and
condition (lines), from the evaluator's groups.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import cast

import numpy as np
import pandas as pd

from mfsmc_jax.analysis.stability import (
    MIXED,
    GroupStability,
    group_class,
    group_stability,
    stable_fractions,
    wilson,
)
from mfsmc_jax.report.claim import (
    REPRODUCED,
    Check,
    Claim,
    ClaimResult,
    missing,
    verdict,
)
from mfsmc_jax.report.markdown import Section, frac, mark, num, sources
from mfsmc_jax.report.paper import (
    ESTIMATED,
    MFSMC_LAWS,
    PAPER_BIAS,
    PAPER_DELAY,
    PAPER_LAM,
)
from mfsmc_jax.report.plotting import new_figure, save
from mfsmc_jax.report.runs import Role, Run, close_to

LETTER = {"stable": "S", "marginal": "M", "unstable": "U", MIXED: "X"}  # the classes in Table d2
MAINS = ("lambda:delay", "lambda:noise")  # the sweeps of the checks (and of the figure)
ONE_OF = ("MFSMC", MFSMC_LAWS)

CLAIM = Claim(
    "lambda",
    "d",
    "Sliding-surface slope λ: 1 works, 2 is marginal, larger is unstable",
    "4.3",
    "A possible solution is to make the controller more aggressive by increasing the "
    "parameter λ from its current value of 1. Further simulations showed that the system "
    "becomes marginally stable with unacceptable oscillations for a value of λ = 2 and "
    "completely unstable for larger values.",
    "Under the paper's conditions (3 ms delay, datasheet noise, 0.01 rad/s bias): λ = 1 "
    "mostly stable, λ = 2 mostly marginal (bounded, oscillating), every λ > 2 mostly "
    "unstable (diverged, growing or drifting), for each MFSMC law; 'mostly X' = more than half "
    "of the flights X at 95% confidence (the Wilson lower bound of X's fraction above 0.5).",
)

ROLES = (
    Role("lambda:delay", "λ x input delay", (), ("mfsmc.lam", "delay.input"), ESTIMATED, one_of=ONE_OF),
    Role(
        "lambda:noise", "λ x sensor noise", (), ("mfsmc.lam", "sensors.noise_scale"), ESTIMATED, one_of=ONE_OF
    ),
    Role(
        "lambda:ideal",
        "λ x delay, no noise, no gyro bias",
        (),
        ("mfsmc.lam", "delay.input"),
        ESTIMATED,
        one_of=ONE_OF,
    ),
    Role(
        "lambda:true",
        "λ x delay, perfect state feedback",
        (),
        ("mfsmc.lam", "delay.input"),
        (("feedback", "true"),),
        one_of=ONE_OF,
    ),
)


def _paper_rows(run: Run) -> np.ndarray:
    return (
        close_to(run.value("delay.input"), PAPER_DELAY)
        & close_to(run.value("sensors.noise_scale"), 1.0)
        & close_to(run.value("sensors.gyro_bias_scale") * run.value("sensors.gyro_bias_phi"), PAPER_BIAS)
    )


def _shown(g: GroupStability | None, status: str) -> str:
    """A group's class and the count and 95% Wilson interval of ``status`` in it."""
    if g is None:
        return "not in grid"
    lo, hi = wilson(g.counts.get(status, 0), g.n)
    return f"{g.status}, {status} {g.counts.get(status, 0)}/{g.n} [{num(lo, 2)}, {num(hi, 2)}]"


def _status(g: GroupStability | None) -> str:
    return "-" if g is None else g.status


def evaluate(runs: dict[str, Run]) -> ClaimResult:
    claim = CLAIM
    mains = [runs[r] for r in MAINS if r in runs]
    if not mains:
        return missing(claim, "lambda:delay or lambda:noise")
    s, x = Section(), Section()
    pooled = pd.concat([r.table[_paper_rows(r)] for r in mains], ignore_index=True)
    laws = [l for l in MFSMC_LAWS if l in set(pooled["controller"])]
    s.text(
        f"Data: {sources(mains)}; the flights at the paper's conditions (delay "
        f"{num(PAPER_DELAY * 1e3)} ms, noise scale 1, gyro bias 0.01 rad/s), pooled: "
        f"{len(pooled)} flights. Fractions with 95% Wilson intervals. A λ's class is stable when more "
        f"than half its flights are stable, else the class more than half have, else mixed; a check "
        f"'mostly X' passes only when the Wilson lower bound of X's fraction is above 0.5."
    )
    rows, checks = [], []
    maj: dict[tuple[str, float], GroupStability] = {}
    for law in laws:
        t = cast(pd.DataFrame, pooled[pooled["controller"] == law])
        for key, g in t.groupby("mfsmc.lam", sort=True):
            lam = cast(float, key)  # the λ of the group
            gs = group_stability(g["status"])
            c, n = gs.counts, gs.n
            maj[(law, float(lam))] = gs
            tf = g.loc[g["diverged"].astype(bool), "t_fail"]
            rows.append(
                [
                    law,
                    num(lam),
                    n,
                    frac(c["stable"], n),
                    frac(c["marginal"], n),
                    frac(c["unstable"], n),
                    maj[(law, float(lam))].status,
                    num(float(tf.median())) if len(tf) else "-",
                ]
            )
    s.table(
        "d1",
        "stability classes against λ at the paper's conditions",
        ["law", "λ", "flights", "stable", "marginal", "unstable", "class", "median t_fail [s]"],
        rows,
    )
    for law in laws:
        lams = sorted(l for (w, l) in maj if w == law)
        m1 = maj.get((law, PAPER_LAM))
        m2 = maj.get((law, 2.0))
        big = [l for l in lams if l > 2.0]
        checks.append(
            Check(
                f"{law}: λ = 1 works (mostly stable): {_shown(m1, 'stable')}",
                None if m1 is None else m1.surely("stable"),
            )
        )
        checks.append(
            Check(
                f"{law}: λ = 2 is marginally stable (mostly marginal): {_shown(m2, 'marginal')}",
                None if m2 is None else m2.surely("marginal"),
            )
        )
        bad = [l for l in big if not maj[(law, l)].surely("unstable")]
        checks.append(
            Check(
                f"{law}: every λ > 2 is unstable (mostly unstable): {len(big) - len(bad)} of {len(big)}"
                + (
                    f" (not: {'; '.join(f'λ = {num(l)} ' + _shown(maj[(law, l)], 'unstable') for l in bad)})"
                    if bad
                    else ""
                ),
                None if not big else not bad,
            )
        )

    # the map over conditions, main and explanation sweeps
    map_rows, firsts, pattern = [], {}, {}
    curves: dict[tuple[str, str], list[tuple[float, pd.Series]]] = {}  # for the figure
    lam_all: list[float] = sorted(
        {float(v) for r in runs.values() if r.role.claim == "lambda" for v in r.table["mfsmc.lam"]}
    )
    for role in ("lambda:delay", "lambda:noise", "lambda:ideal", "lambda:true"):
        r = runs.get(role)
        if r is None:
            continue
        axis = "sensors.noise_scale" if role == "lambda:noise" else "delay.input"
        vals = r.value(axis)
        for law in [l for l in MFSMC_LAWS if l in r.laws()]:
            t = r.law(law)
            p = r.table.index.get_indexer(t.index)
            for v in sorted(set(vals[p])):
                g = cast(pd.DataFrame, t[vals[p] == v])
                if role in MAINS:
                    curves.setdefault((role, law), []).append((v, stable_fractions(g, "mfsmc.lam")))
                cls = {float(cast(float, l)): group_class(gg["status"]) for l, gg in g.groupby("mfsmc.lam")}
                ns = [l for l in sorted(cls) if cls[l] != "stable"]
                un = [l for l in sorted(cls) if cls[l] == "unstable"]
                firsts[(role, law, float(v))] = (ns[0] if ns else None, un[0] if un else None)
                cond = f"delay {num(v * 1e3)} ms" if axis == "delay.input" else f"noise x{num(v)}"
                big = [l for l in cls if l > 2.0]
                pat = (
                    cls.get(PAPER_LAM) == "stable"
                    and cls.get(2.0) == "marginal"
                    and bool(big)
                    and all(cls[l] == "unstable" for l in big)
                )
                pattern[(role, law, cond)] = pat
                map_rows.append(
                    [role, law, cond]
                    + [LETTER.get(cls.get(l, ""), "") for l in lam_all]
                    + [num(ns[0]) if ns else "-", num(un[0]) if un else "-", mark(pat)]
                )
    s.table(
        "d2",
        "class per λ (S stable, M marginal, U unstable: more than half of the flights; X mixed: "
        "no class has more than half) in every condition swept; "
        "lambda:ideal = no noise and no gyro bias (estimator kept), lambda:true = perfect state feedback",
        ["sweep", "law", "condition"]
        + [f"λ={num(l)}" for l in lam_all]
        + ["first λ not stable", "first λ unstable", "paper's pattern"],
        map_rows,
    )
    holds = [f"{ro} {law} {cond}" for (ro, law, cond), p in pattern.items() if p]
    s.text(
        "The paper's pattern (λ = 1 stable, λ = 2 marginal, every larger λ unstable) holds in: "
        + (", ".join(holds) if holds else "none of the conditions swept")
        + "."
    )
    for role, axis_name in (("lambda:delay", "delay"), ("lambda:noise", "noise scale")):
        per = {}
        for (ro, law, v), (_, b) in firsts.items():
            if ro == role:
                per.setdefault(law, []).append(
                    f"{num(v * 1e3) + ' ms' if role == 'lambda:delay' else 'x' + num(v)}: "
                    f"{num(b) if b else 'none'}"
                )
        if per:
            s.text(
                f"First unstable λ against the {axis_name}: "
                + "; ".join(f"{law} " + ", ".join(v) for law, v in per.items())
                + "."
            )

    if verdict(checks) != REPRODUCED:
        x.text(
            "Where the boundary sits depends on modelling choices the paper does not fix: the "
            "estimator (complementary-filter and low-pass lags, the sliding-mode differentiator "
            "on the sonar altitude and its Lipschitz bound), the actuator model mismatch "
            "(τ̂ = 0.3 s against 0.25 s), the input-gain bounds (model.uncertainty), the "
            "discretisation at 400 Hz, and what counts as 'marginal' (the oscillation index "
            "thresholds of [sweep.classify]). Evidence from the explanation sweeps:"
        )
        lines = []
        for role, what in (
            ("lambda:ideal", "ideal sensors (no noise, no bias)"),
            ("lambda:true", "perfect state feedback"),
        ):
            r = runs.get(role)
            if r is None:
                lines.append(f"{what}: not run (role `{role}`).")
                continue
            div = int(cast(pd.Series, r.table["diverged"]).astype(bool).sum())
            fs = [
                f"{law} at delay {num(v * 1e3)} ms: first λ not stable {num(a) if a else 'none'}, "
                f"first unstable {num(b) if b else 'none'}"
                for (ro, law, v), (a, b) in firsts.items()
                if ro == role
            ]
            lines.append(
                f"{what} (`{r.label}`): {div} of {len(r.table)} flights diverged; " + "; ".join(fs) + "."
            )
        x.bullets(lines)
        spans = {}
        for role in MAINS:
            for (ro, law, _), (_, b) in firsts.items():
                if ro == role:
                    spans.setdefault((role, law), []).append(b if b is not None else math.inf)
        step = min(np.diff(lam_all)) if len(lam_all) > 1 else math.nan
        wide = lambda role: [
            law
            for (ro, law), v in spans.items()  # noqa: E731
            if ro == role and max(v) - min(v) > step * 1.01
        ]
        if spans:
            d_wide, n_wide = wide("lambda:delay"), wide("lambda:noise")
            x.text(
                f"Across the delays swept the first unstable λ moves by more than one grid step "
                f"for {', '.join(d_wide) or 'no law'}; across the noise scales for "
                f"{', '.join(n_wide) or 'no law'}"
                + (" — the sensor noise, not the delay, sets the boundary." if n_wide and not d_wide else ".")
            )
        tr = runs.get("lambda:true")
        if tr is not None:
            div = int(cast(pd.Series, tr.table["diverged"]).astype(bool).sum())
            x.text(
                "Reading: "
                + (
                    "with perfect state feedback no flight diverges at any λ, so the divergence at "
                    "λ >= 2 comes from the estimated feedback, not from the law, the delay or the "
                    "discretisation alone."
                    if div == 0
                    else f"{div} flights diverge even with perfect state feedback, so the law itself (with "
                    "the delay and the discretisation) loses stability there."
                )
            )
    key = "; ".join(
        f"{law}: λ=1 {_status(maj.get((law, 1.0)))}, λ=2 {_status(maj.get((law, 2.0)))}" for law in laws
    )
    used = mains + [runs[r] for r in ("lambda:ideal", "lambda:true") if r in runs]
    figure_laws = [l for l in MFSMC_LAWS if any(l in r.laws() for r in mains)]
    data = {"mains": [r.role.name for r in mains], "laws": figure_laws, "curves": curves}
    return ClaimResult(claim, checks, s.blocks, x.blocks, used, key, data)


def figure(result: ClaimResult, folder: Path) -> Path | None:
    """Fraction stable against λ: one row per main sweep, one column per law."""
    if "curves" not in result.data:
        return None
    mains, laws, curves = result.data["mains"], result.data["laws"], result.data["curves"]
    fig = new_figure(6.4, 2.3 * len(mains))
    axes = np.array(fig.subplots(len(mains), len(laws), sharex=True, sharey=True, squeeze=False))
    for row, role in enumerate(mains):
        for col, law in enumerate(laws):
            ax = axes[row, col]
            for v, f in curves.get((role, law), []):
                lab = f"{num(v * 1e3)} ms" if role == "lambda:delay" else f"x{num(v)}"
                ax.plot(f.index, f.to_numpy(), "o-", ms=3, label=lab)
            ax.set_title(f"{law}, {role}", fontsize=8)
            ax.grid(alpha=0.3)
            if col == 0:
                ax.set_ylabel("fraction stable", fontsize=8)
                ax.legend(title="delay" if role == "lambda:delay" else "noise", fontsize=8, title_fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("λ [1/s]")
    return save(fig, folder, CLAIM.key)
