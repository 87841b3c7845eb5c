"""Claim (e): Levant's HOSM loses stability with minor feedback delays or estimation errors.

Reading: causally, with "loses stability" = not more than half of the flights stable (the class
of :func:`mfsmc_jax.analysis.stability.group_class` is not ``stable``; a sustained oscillation
counts, divergence is not required). Check 3 reads the Wilson interval: under the paper's
conditions the upper bound of the stable fraction must be below 0.5. Three checks (:func:`hosm_checks`) on
a pair of sweeps, one with the paper's estimator over delay x noise (role ``hosm``) and one with
perfect state feedback over delay (``hosm:true``):

1. a delay of at most :data:`SMALL_DELAY` destabilises a configuration that is stable without
   delay;
2. the paper's estimator destabilises it at a delay (<= :data:`SMALL_DELAY`) at which perfect
   feedback is stable;
3. under the paper's conditions (estimator, 3 ms, datasheet noise) it is not stable.

The verdict is for the package's default law (relative degree r = 2, ``hosm_order = 2``). The
same checks on the r = 3 law (``hosm:r3``, ``hosm:r3-true``; the relative degree the 0.25 s rotor
lag gives) are an explanation test, shown but not in the verdict.

No figure.
"""

from __future__ import annotations

import math
from typing import cast

import pandas as pd

from mfsmc_jax.analysis.stability import group_stability, repeated_flights
from mfsmc_jax.report.claim import (
    REPRODUCED,
    Check,
    Claim,
    ClaimResult,
    missing,
    verdict,
)
from mfsmc_jax.report.markdown import Section, bold, checklist, frac, num, sources
from mfsmc_jax.report.paper import ESTIMATED, PAPER_DELAY
from mfsmc_jax.report.runs import Role, Run, not_diverged

SMALL_DELAY = 0.003  # s: "relatively minor" feedback delays: up to the paper's 3 ms

CLAIM = Claim(
    "hosm",
    "e",
    "Levant's HOSM loses stability with minor delays or estimation errors",
    "2.2",
    "Simulations of the MFSMC algorithm proposed by Levant [18] showed that instability "
    "occurs even for relatively minor feedback delays or state estimation errors, thus it "
    "was discounted as a candidate for implementation.",
    "Read causally, with 'loses stability' = not more than half of the flights stable "
    "(a sustained oscillation counts; divergence is not required): (1) a delay of at most "
    "3 ms destabilises a configuration that is stable without delay; (2) the paper's "
    "estimator destabilises it at a delay (<= 3 ms) at which perfect feedback is stable; "
    "(3) under the paper's conditions it is not stable at 95% confidence (the Wilson upper "
    "bound of the stable fraction below 0.5).",
)

ROLES = (
    Role(
        "hosm",
        "HOSM (r = 2), estimator, delay x noise",
        ("hosm",),
        ("delay.input",),
        ESTIMATED + (("hosm_order", 2),),
    ),
    Role(
        "hosm:true",
        "HOSM (r = 2), perfect feedback, delay",
        ("hosm",),
        ("delay.input",),
        (("feedback", "true"), ("hosm_order", 2)),
    ),
    Role(
        "hosm:r3",
        "HOSM (r = 3), estimator, delay x noise",
        ("hosm",),
        ("delay.input",),
        ESTIMATED + (("hosm_order", 3),),
    ),
    Role(
        "hosm:r3-true",
        "HOSM (r = 3), perfect feedback, delay",
        ("hosm",),
        ("delay.input",),
        (("feedback", "true"), ("hosm_order", 3)),
    ),
)


def groups(run: Run) -> list[dict]:
    """HOSM flights grouped by (delay, noise scale): classes and median RMS and oscillation."""
    t = run.law("hosm")
    p = run.table.index.get_indexer(t.index)
    d, nz = run.value("delay.input")[p], run.value("sensors.noise_scale")[p]
    out = []
    for key, g in t.groupby([d, nz], sort=True):
        dv, nv = cast(tuple, key)  # grouped by two keys
        ok = not_diverged(g)
        out.append(
            {
                "delay": float(dv),
                "noise": float(nv),
                "n": len(g),
                "counts": (gs := group_stability(g["status"], repeated_flights(g))).counts,
                "status": gs.status,
                "group": gs,
                "diverged": len(g) - len(ok),
                "rms_z": float(cast(pd.Series, ok["rms_z"]).median()) if len(ok) else math.nan,
                "rms_phi": float(cast(pd.Series, ok["rms_phi"]).median()) if len(ok) else math.nan,
                "osc_phi": float(cast(pd.Series, ok["osc_phi"]).median()) if len(ok) else math.nan,
            }
        )
    return out


def hosm_checks(est: Run | None, true: Run | None, label: str) -> list[Check]:
    """The three checks of claim (e) on one pair of sweeps (estimator, perfect feedback)."""
    tg = groups(true) if true is not None else []
    eg = groups(est) if est is not None else []
    small = lambda d: 0.0 < d <= SMALL_DELAY + 1e-12  # noqa: E731
    cls = lambda g: g["group"].text()  # noqa: E731

    # (1) a minor delay destabilises a configuration that is stable without delay
    configs = [("perfect feedback", tg)] + [
        (f"estimator, noise x{num(n)}", [g for g in eg if g["noise"] == n])
        for n in sorted({g["noise"] for g in eg})
    ]
    parts, hits, evaluable = [], 0, False
    for name, gs in configs:
        base = [g for g in gs if g["delay"] == 0.0]
        near = sorted((g for g in gs if small(g["delay"])), key=lambda g: g["delay"])
        if not base or not near:
            continue
        evaluable = True
        lost = [g for g in near if g["group"].surely_not_stable()]
        if not base[0]["group"].surely("stable"):
            parts.append(f"{name}: not surely stable at 0 ms, {cls(base[0])}")
        elif lost:
            hits += 1
            parts.append(
                f"{name}: {cls(base[0])} at 0 ms, {cls(lost[0])} at {num(lost[0]['delay'] * 1e3)} ms"
            )
        else:
            parts.append(f"{name}: stable up to {num(near[-1]['delay'] * 1e3)} ms")
    checks = [
        Check(
            f"{label}: a minor delay (<= {num(SMALL_DELAY * 1e3)} ms) destabilises a "
            f"configuration that is stable without delay: " + ("; ".join(parts) or "no data"),
            bool(hits) if evaluable else None,
        )
    ]

    # (2) the estimator destabilises it at a minor delay where perfect feedback is stable
    parts, hits, evaluable = [], 0, False
    for d in sorted({g["delay"] for g in tg if g["delay"] <= SMALL_DELAY + 1e-12}):
        t = [g for g in tg if g["delay"] == d][0]
        e = [g for g in eg if g["delay"] == d]
        if not e:
            continue
        evaluable = True
        worse = [g for g in e if g["group"].surely_not_stable()]
        if t["group"].surely("stable") and worse:
            hits += 1
            parts.append(f"{num(d * 1e3)} ms: perfect feedback {cls(t)}, estimator {cls(worse[0])}")
    if evaluable and not hits:
        ts = sorted({g["status"] for g in tg if g["delay"] <= SMALL_DELAY + 1e-12})
        es = sorted({g["status"] for g in eg if g["delay"] <= SMALL_DELAY + 1e-12})
        parts.append(
            f"at no delay <= {num(SMALL_DELAY * 1e3)} ms (perfect feedback: {', '.join(ts)}; "
            f"estimator: {', '.join(es)})"
        )
    checks.append(
        Check(
            f"{label}: state estimation errors destabilise it where perfect feedback "
            f"is stable: " + ("; ".join(parts) or "no data"),
            bool(hits) if evaluable else None,
        )
    )

    # (3) under the paper's conditions it is not stable
    paper = [g for g in eg if math.isclose(g["delay"], PAPER_DELAY, rel_tol=1e-6) and g["noise"] == 1.0]
    checks.append(
        Check(
            f"{label}: under the paper's conditions (estimator, {num(PAPER_DELAY * 1e3)} ms, datasheet "
            f"noise) it is not stable (Wilson upper bound of the stable fraction < 0.5): "
            + (cls(paper[0]) if paper else "not in grid"),
            paper[0]["group"].surely_not_stable() if paper else None,
        )
    )
    return checks


def evaluate(runs: dict[str, Run]) -> ClaimResult:
    claim = CLAIM
    est, true = runs.get("hosm"), runs.get("hosm:true")
    if est is None and true is None:
        return missing(claim, "hosm")
    s, x = Section(), Section()
    used = [r for r in (est, true) if r]
    s.text(
        f"Data: {sources(used)}; Levant's quasi-continuous law with the package's gains and "
        f"the relative degree it assumes by default (hosm_order = 2). 'Not stable' = marginal or "
        f"unstable."
    )

    def rows_of(rs):
        rows = []
        for r in rs:
            fb = r.sweep.config.feedback
            for g in groups(r):
                c = g["counts"]
                rows.append(
                    [
                        r.role.name,
                        f"r={r.sweep.config.hosm_order}, {fb}",
                        num(g["delay"] * 1e3),
                        num(g["noise"]) if fb == "estimated" else "-",
                        g["n"],
                        frac(c["stable"], g["n"]),
                        c["marginal"],
                        c["unstable"],
                        g["status"],
                        g["diverged"],
                        num(g["rms_z"]),
                        num(g["rms_phi"]),
                        num(g["osc_phi"]),
                    ]
                )
        return rows

    header = [
        "sweep",
        "law, feedback",
        "delay [ms]",
        "noise scale",
        "flights",
        "stable",
        "marginal",
        "unstable",
        "class",
        "diverged (left out of the medians)",
        "median RMS z [m]",
        "median RMS φ [rad]",
        "median osc φ [rad/s]",
    ]
    s.table("e1", "HOSM stability against the input delay", header, rows_of(used))
    checks = hosm_checks(est, true, "r = 2")
    div = sum(int(cast(pd.Series, r.table["diverged"]).astype(bool).sum()) for r in used)
    total = sum(len(r.table) for r in used)
    s.text(f"Diverged flights: {div} of {total}.")
    ideal = [g for g in groups(true) if g["delay"] == 0.0] if true is not None else []
    if verdict(checks) != REPRODUCED:
        x.text(
            "Modelling choices that matter here: the relative degree the law assumes "
            "(hosm_order; the 0.25 s rotor lag makes it 3, while the paper's Eq. 2 sliding "
            "variable and the package default use 2), its relay gains (hosm.alpha_*, not "
            "published), the 400 Hz discretisation of a discontinuous law, and which "
            "derivatives the estimator supplies."
        )
        if ideal and ideal[0]["status"] != "stable":
            x.text(
                f"With the default r = 2 the law is {ideal[0]['status']} even with perfect "
                f"feedback and no delay (median oscillation index of φ "
                f"{num(ideal[0]['osc_phi'], 3)} rad/s), so there is no stable baseline for a "
                f"delay or the estimator to destabilise."
            )
    alt = [runs.get("hosm:r3"), runs.get("hosm:r3-true")]
    if any(alt):
        x.table(
            "e2",
            "Explanation test: the r = 3 law (the relative degree the 0.25 s rotor lag "
            "gives from U to the outputs; hosm_order = 3, which also feeds back the estimated "
            "accelerations)",
            header,
            rows_of([r for r in alt if r]),
        )
        alt_checks = hosm_checks(alt[0], alt[1], "r = 3")
        x.text(
            "The claim's checks applied to the r = 3 sweeps (not part of the verdict, which is "
            f"for the package's default law) give {bold(verdict(alt_checks))}:\n\n" + checklist(alt_checks)
        )
        if alt[1] is not None:
            tg = groups(alt[1])
            ok = [g["delay"] for g in tg if g["status"] == "stable"]
            bad = [g["delay"] for g in tg if g["status"] != "stable"]
            if ok and not bad:
                eg = groups(alt[0]) if alt[0] is not None else []
                lost = sorted({g["delay"] for g in eg if g["status"] != "stable"})
                zero = sorted({g["status"] for g in eg if g["delay"] == 0.0})
                x.text(
                    f"With perfect feedback the r = 3 law is stable at every delay swept, up to "
                    f"{num(max(ok) * 1e3)} ms: a delay alone does not destabilise it. With the "
                    f"estimator it is {'/'.join(zero) or 'not swept'} at zero delay and "
                    + (
                        f"not stable (at some noise level) at {', '.join(num(d * 1e3) for d in lost)} ms"
                        if lost
                        else "stable at every delay"
                    )
                    + "."
                )
            elif bad:
                x.text(
                    f"With perfect feedback the r = 3 law is not stable from "
                    f"{num(min(bad) * 1e3)} ms of delay on."
                )
    else:
        x.text("Explanation test with the r = 3 law not run (roles `hosm:r3`, `hosm:r3-true`).")
    key = f"r = 2, perfect feedback, no delay: {ideal[0]['status'] if ideal else '-'}; diverged {div}/{total}"
    return ClaimResult(claim, checks, s.blocks, x.blocks, used + [r for r in alt if r], key)


figure = None
