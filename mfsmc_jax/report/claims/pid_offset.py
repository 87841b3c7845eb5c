"""Claim (a): with PID, the true angles settle to -τ·b (the gyro bias through the filter).

Reading (docs/model.md §4 and §6): the complementary filter (Eq. 17, τ = 1 s) puts the estimate τ·b
above the truth, so a controller that drives the estimate to zero leaves the true angle at -τ·b.
Tested on a constant hover over the gyro bias and the filter τ (role ``pid_offset``). A final
angle matches the prediction within max(:data:`OFFSET_REL_TOL` of it, :data:`OFFSET_ABS_TOL`);
a grid point counts only if its class is stable (more than half of its flights stable,
:func:`mfsmc_jax.analysis.stability.group_class`; otherwise its final errors are snapshots of an
oscillation, not offsets); the tables show the Wilson interval of the stable fraction beside it.

Explanation tests: the same PID on the default trajectory (``pid_offset:trajectory``: whether
manoeuvres hide the offset) and on a hover against the drag coefficient (``pid_offset:drag``:
whether the accelerometer/drag loop decides which points settle).

Figure: final true angle against the prediction, one marker per angle, hollow where the grid
point did not settle.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import cast

import numpy as np
import pandas as pd

from mfsmc_jax.analysis.stability import group_stability
from mfsmc_jax.names import ANGLES, DOF_SYMBOL
from mfsmc_jax.report.claim import Check, Claim, ClaimResult, missing
from mfsmc_jax.report.markdown import Section, frac, half, mark, num, sources
from mfsmc_jax.report.paper import ESTIMATED, PAPER_BIAS, PAPER_CF_TAU
from mfsmc_jax.report.plotting import new_figure, save
from mfsmc_jax.report.runs import Role, Run, not_diverged
from mfsmc_jax.report.statistics import mean_ci, welch_ci

OFFSET_REL_TOL = 0.20  # measured offset within 20% of -cf_tau * b ...
OFFSET_ABS_TOL = 1e-3  # ... or within 1 mrad, whichever is larger [rad]

CLAIM = Claim(
    "pid_offset",
    "a",
    "PID attitude offset: the true angles settle to -τ·b",
    "4.3",
    "For the results of the PID controller (Fig. 1), the three Euler angles settle to "
    "-0.01 rad due to the bias of 0.01 rad that was added to the gyroscope model. State "
    "estimation results (Fig. 1) show that the estimated values for the Euler angles are "
    "driven to zero, which confirms that the controllers are acting as intended",
    "docs/model.md §4 and §6 read this as the complementary filter (Eq. 17, τ = 1 s) putting the "
    "estimate τ·b above the truth, so a controller that drives the estimate to zero leaves "
    "the true angle at -τ·b (-0.01 rad for b = 0.01 rad/s). Tested on a constant hover (no "
    "reference motion, so no tracking lag) over the gyro bias and the filter τ.",
    f"Offsets match a prediction within max({OFFSET_REL_TOL:.0%}, {OFFSET_ABS_TOL * 1e3:g} mrad)",
)

ROLES = (
    Role(
        "pid_offset",
        "PID on a hover, gyro bias x filter τ",
        ("pid",),
        ("sensors.gyro_bias_scale", "estimator.cf_tau"),
        ESTIMATED,
        hover=True,
    ),
    Role(
        "pid_offset:drag",
        "PID on a hover, filter τ x drag coefficient",
        ("pid",),
        ("estimator.cf_tau", "plant.kt"),
        ESTIMATED,
        hover=True,
    ),
    Role(
        "pid_offset:trajectory",
        "PID on the default trajectory, gyro bias",
        ("pid",),
        ("sensors.gyro_bias_scale",),
        ESTIMATED,
        hover=False,
    ),
)


def groups(run: Run) -> list[dict]:
    """PID flights grouped by (bias scale, cf_tau, kt): offsets against -cf_tau * b per axis."""
    t = run.law("pid")
    pos = run.table.index.get_indexer(t.index)
    scale = run.value("sensors.gyro_bias_scale")[pos]
    bias = {a: run.value(f"sensors.gyro_bias_{a}")[pos] * scale for a in ANGLES}
    tau, kt = run.value("estimator.cf_tau")[pos], run.value("plant.kt")[pos]
    out = []
    for key, g in t.groupby([scale, tau, kt], sort=True):
        sv, tv, kv = cast(tuple, key)  # grouped by three keys
        sel = (scale == sv) & (tau == tv) & (kt == kv)
        ok = not_diverged(g)
        row = {
            "scale": float(sv),
            "tau": float(tv),
            "kt": float(kv),
            "n": len(g),
            "n_ok": len(ok),
            "status": (gst := group_stability(g["status"])).status,
            "counts": gst.counts,
            "group": gst,
        }
        for a in ANGLES:
            b = float(bias[a][sel][0])
            row[f"b_{a}"] = b
            row[f"pred_{a}"] = -float(tv) * b
            row[f"fin_{a}"] = mean_ci(ok[f"final_{a}"])
            row[f"est_{a}"] = mean_ci(ok[f"rms_est_{a}"])
            row[f"rms_{a}"] = mean_ci(ok[f"rms_{a}"])
        row["match"] = row["group"].surely("stable") and all(
            offset_ok(row[f"fin_{a}"].mean, row[f"pred_{a}"]) for a in ANGLES
        )
        out.append(row)
    return out


def offset_ok(mean: float, pred: float) -> bool:
    return bool(np.isfinite(mean) and abs(mean - pred) <= max(OFFSET_REL_TOL * abs(pred), OFFSET_ABS_TOL))


def _at_paper_point(g: dict) -> bool:
    return all(math.isclose(g[f"b_{a}"], PAPER_BIAS, rel_tol=1e-6) for a in ANGLES) and math.isclose(
        g["tau"], PAPER_CF_TAU, rel_tol=1e-6
    )


def evaluate(runs: dict[str, Run]) -> ClaimResult:
    claim = CLAIM
    run = runs.get("pid_offset")
    if run is None:
        return missing(claim, "pid_offset")
    s, x = Section(), Section()
    gs = groups(run)
    m = run.sweep.params.metrics
    window = f"[{num(float(m.eval_start))}, {num(run.sweep.config.duration)}] s"
    s.text(
        f"Data: {sources([run])}; PID, constant hover, {num(run.sweep.config.duration)} s "
        f"flights; final = true angle error at the end of the flight; estimated-error RMS over "
        f"the evaluation window {window}. Predicted = -cf_tau·b per axis."
    )
    rows = []
    for g in gs:
        cells = [num(g["scale"]), num(g["b_phi"]), num(g["tau"]), num(g["pred_phi"])]
        for a in ANGLES:
            cells += [num(g[f"fin_{a}"].mean), half(g[f"fin_{a}"])]
        est = max(g[f"est_{a}"].mean for a in ANGLES)
        match = all(offset_ok(g[f"fin_{a}"].mean, g[f"pred_{a}"]) for a in ANGLES)
        cells += [num(est), frac(g["counts"]["stable"], g["n"]), g["n"] - g["n_ok"], mark(match)]
        rows.append(cells)
    s.table(
        "a1",
        "PID final true angle errors on a hover against the prediction -cf_tau·b "
        f"(mean and 95% CI half-width over seeds; 'matches': every angle within "
        f"max({OFFSET_REL_TOL:.0%}, {OFFSET_ABS_TOL * 1e3:g} mrad) of the prediction)",
        [
            "bias scale",
            "b [rad/s]",
            "cf_tau [s]",
            "predicted [rad]",
            "final φ",
            "±",
            "final θ",
            "±",
            "final ψ",
            "±",
            "est. RMS max(φ,θ,ψ) [rad]",
            "stable",
            "diverged (left out of the means)",
            "matches",
        ],
        rows,
    )

    checks = []
    paper = [g for g in gs if _at_paper_point(g)]
    if paper:
        g = paper[0]
        settled = g["status"] == "stable"
        for a in ANGLES:
            e = g[f"fin_{a}"]
            checks.append(
                Check(
                    f"{DOF_SYMBOL[a]} settles to {num(g[f'pred_{a}'])} rad (b = {num(PAPER_BIAS)} rad/s, τ = "
                    f"{num(PAPER_CF_TAU)} s): measured {num(e.mean)} ± {half(e)} rad, {g['group'].text()}",
                    settled and offset_ok(e.mean, g[f"pred_{a}"]),
                )
            )
        worst = max(g[f"est_{a}"].mean for a in ANGLES)
        limit = OFFSET_REL_TOL * abs(g["pred_phi"])
        checks.append(
            Check(
                f"the estimated angles are driven to zero: largest estimated-error RMS over {window} is "
                f"{num(worst)} rad (<= {OFFSET_REL_TOL:.0%} of |τ·b| = {num(limit)} rad)",
                bool(worst <= limit),
            )
        )
    else:
        checks.append(Check("the paper's point (b = 0.01 rad/s, τ = 1 s) is in the grid", None))
    taus = {g["tau"] for g in gs if g["scale"] != 0}
    bad = [
        g
        for g in gs
        if not (
            g["status"] == "stable" and all(offset_ok(g[f"fin_{a}"].mean, g[f"pred_{a}"]) for a in ANGLES)
        )
    ]
    unsettled = [g for g in gs if g["status"] != "stable"]
    if len(taus) >= 2:
        checks.append(
            Check(
                f"the angles settle to -τ·b over the whole grid (bias scale x τ, {len(taus)} values of τ "
                f"with b ≠ 0): {len(gs) - len(bad)} of {len(gs)} grid points settle (class "
                f"stable) and match in all three angles"
                + (
                    " (not: "
                    + ", ".join(f"bias scale {num(g['scale'])} / τ {num(g['tau'])}" for g in bad)
                    + ")"
                    if bad
                    else ""
                ),
                not bad,
            )
        )
    else:
        checks.append(
            Check("the angles settle to -τ·b over the grid (needs 2 or more values of τ with b ≠ 0)", None)
        )
    if unsettled:
        pts = ", ".join(f"bias scale {num(g['scale'])} / τ {num(g['tau'])}: {g['status']}" for g in unsettled)
        s.text(
            f"Grid points that did not settle (class not stable): {pts}. Their final errors "
            f"are snapshots of an oscillation, not offsets."
        )

    # explanation: the default trajectory
    tr = runs.get("pid_offset:trajectory")
    if tr is not None:
        t = tr.law("pid")
        scale = tr.value("sensors.gyro_bias_scale")[tr.table.index.get_indexer(t.index)]
        tau0 = float(tr.value("estimator.cf_tau")[0])
        rows, by = [], {}
        for sc in sorted(set(scale)):
            g = not_diverged(cast(pd.DataFrame, t[scale == sc]))
            by[sc] = g
            rows.append(
                [num(sc), num(-tau0 * sc * float(tr.value("sensors.gyro_bias_phi")[0]))]
                + sum(
                    ([num(mean_ci(g[f"final_{a}"]).mean), half(mean_ci(g[f"final_{a}"]))] for a in ANGLES), []
                )
                + [f"{len(g)}/{int((scale == sc).sum())}"]
            )
        x.table(
            "a2",
            f"Explanation test: the same PID on the default trajectory "
            f"({num(tr.sweep.config.duration)} s flights, final = true error at the end)",
            ["bias scale", "predicted [rad]", "final φ", "±", "final θ", "±", "final ψ", "±", "not diverged"],
            rows,
        )
        if 0.0 in by and 1.0 in by:
            effect = {a: welch_ci(by[1.0][f"final_{a}"], by[0.0][f"final_{a}"]) for a in ANGLES}
            pred = -tau0 * float(tr.value("sensors.gyro_bias_phi")[0])
            zero = {a: mean_ci(by[0.0][f"final_{a}"]).mean for a in ANGLES}
            lag = max(abs(v) for v in zero.values())
            x.text(
                "On the trajectory, the final errors without any bias are already "
                + ", ".join(f"{DOF_SYMBOL[a]} {num(zero[a])}" for a in ANGLES)
                + f" rad (largest {num(lag)} rad, {num(lag / abs(pred), 2)} times the predicted "
                f"offset)"
                + (": tracking error of the PID left from the manoeuvres" if lag > abs(pred) else "")
                + ". The part due "
                "to the bias (bias scale 1 minus 0, Welch 95% CI) is "
                + ", ".join(f"{DOF_SYMBOL[a]} {num(effect[a].mean)} ± {half(effect[a])}" for a in ANGLES)
                + f" rad against the predicted {num(pred)} rad: "
                + ", ".join(
                    f"{DOF_SYMBOL[a]} {'matches' if offset_ok(effect[a].mean, pred) else 'does not match'}"
                    for a in ANGLES
                )
                + (
                    ". So a flight of this length on this trajectory does not show the offset; the "
                    "hover flights of Table a1 do."
                    if not all(offset_ok(effect[a].mean, pred) for a in ANGLES)
                    else ". The bias effect shows even on the trajectory."
                )
            )
    if unsettled or bad:
        x.text(
            "Modelling choice behind the points that do not settle: the roll and pitch "
            "estimates come from the accelerometer, whose angles lag the true tilt by the "
            "translational-drag dynamics (plant.kt, time constant m/kt; docs/model.md §1 chose "
            "kt = 0.25 kg/s, the paper gives no drag); with a short filter τ the complementary "
            "filter trusts that lagging signal more, and a PID loop through it with little margin "
            "rings or grows. Yaw (magnetometer) has no such loop."
        )
    dr = runs.get("pid_offset:drag")
    if dr is not None:
        dg = groups(dr)
        rows = [
            [num(g["tau"]), num(g["kt"]), num(g["pred_phi"])]
            + sum(([num(g[f"fin_{a}"].mean), half(g[f"fin_{a}"])] for a in ANGLES), [])
            + [g["group"].text(), mark(g["match"])]
            for g in dg
        ]
        x.table(
            "a3",
            f"Explanation test of that: the hover flights against the drag coefficient "
            f"({sources([dr])}, bias scale {num(dg[0]['scale'])})",
            [
                "cf_tau [s]",
                "kt [kg/s]",
                "predicted [rad]",
                "final φ",
                "±",
                "final θ",
                "±",
                "final ψ",
                "±",
                "class (stable count [95% Wilson])",
                "matches",
            ],
            rows,
        )
        parts, upward, mixed = [], True, False
        for tv in sorted({g["tau"] for g in dg}):
            ks = sorted((g for g in dg if g["tau"] == tv), key=lambda g: g["kt"])
            flags = [g["match"] for g in ks]
            upward &= flags == sorted(flags)  # no match below a non-match: an upper set of kt
            mixed |= any(flags) and not all(flags)
            good = [num(g["kt"]) for g in ks if g["match"]]
            parts.append(
                f"τ = {num(tv)} s settles to -τ·b at kt = {', '.join(good) or 'none'} of "
                f"{', '.join(num(g['kt']) for g in ks)} kg/s"
            )
        x.text(
            "Result: "
            + "; ".join(parts)
            + ". "
            + (
                "The explanation holds: at every τ the offset appears exactly from some drag "
                "coefficient on, so whether -τ·b is reached depends on the drag/accelerometer loop."
                if upward and mixed
                else "Every point settles to -τ·b, whatever the drag: with this PID the "
                "drag/accelerometer loop does not decide it (with the first release's "
                "pole-placement PID, phase margin 8 deg on that loop, the short filter τ = 0.5 s "
                "did not settle at kt <= 0.25 kg/s)."
                if all(g["match"] for g in dg)
                else "The explanation is not confirmed by this sweep: the settling does not follow the drag "
                "coefficient monotonically."
            )
        )
    elif bad:
        x.text("Explanation test not run (role `pid_offset:drag`).")
    paper_g = paper[0] if paper else None
    key = (
        (
            "hover, b = 0.01, τ = 1: final φ/θ/ψ = "
            + "/".join(num(paper_g[f"fin_{a}"].mean, 3) for a in ANGLES)
            + " rad vs -0.01"
        )
        if paper_g
        else ""
    )
    return ClaimResult(
        claim, checks, s.blocks, x.blocks, [r for r in (run, tr) if r], key, data={"groups": gs}
    )


def figure(result: ClaimResult, folder: Path) -> Path | None:
    """Final true angle against -τ·b on the hover grid (from the evaluator's groups)."""
    if "groups" not in result.data:
        return None
    gs = result.data["groups"]
    fig = new_figure(4.2, 3.4)
    ax = fig.subplots()
    for a, m in zip(ANGLES, ("o", "s", "^")):
        pr = np.array([g[f"pred_{a}"] for g in gs])
        me = np.array([g[f"fin_{a}"].mean for g in gs])
        st = np.array([g["status"] == "stable" for g in gs])
        ax.plot(pr[st], me[st], m, ls="none", label=DOF_SYMBOL[a], alpha=0.8)
        ax.plot(pr[~st], me[~st], m, ls="none", mfc="none", color="grey")
    lim = [min(g["pred_phi"] for g in gs) * 1.2 - 0.002, 0.002]
    ax.plot(lim, lim, "k--", lw=0.8, label="-τ·b")
    ax.set_ylim(lim[0] * 1.5, 0.01)
    ax.set_xlabel("predicted -τ·b [rad]")
    ax.set_ylabel("final true angle [rad]")
    ax.set_title("(a) PID on a hover (hollow: not settled)", fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return save(fig, folder, CLAIM.key)
