"""Claim (g): the paper's Fig. 1 itself: on its simulated flight the PID's true angles settle near
-0.01 rad and the estimates to zero.

Claim (a) tests the mechanism (-τ·b) on a long hover; this claim reads the figure's own flight:
the package's default 10 s trajectory (every reference constant from 8.5 s on), PID, the paper's
conditions, against the drag coefficient ``plant.kt`` when the sweep has it as an axis (the
paper gives no drag; docs/model.md §1). Role ``fig1``.

Reading (fixed before the data were seen): for each angle, both the true error at the end of
the flight (``final_*``, the value at 10 s) and its RMS over the evaluation window (``rms_*``
with ``metrics.eval_start`` = 8.5 s: the window average of the tail's size; equal to ``|mean|``
for a constant tail) lie within :data:`FIG1_TOL` of the paper's -0.01 rad (0.01 in size for the
RMS), and the estimated errors' RMS over the window is at most :data:`FIG1_TOL`; the grid point
must be of class stable. The tolerance is half the claimed value: the resolution at which a value
read off the paper's figure (a 0.01 rad offset on an axis of tenths) is told from 0 and from
-0.02.

No figure: Table g1 holds the numbers.
"""

from __future__ import annotations

from typing import cast

import numpy as np
import pandas as pd

from mfsmc_jax.analysis.stability import group_stability
from mfsmc_jax.names import ANGLES, DOF_SYMBOL
from mfsmc_jax.params import default_params
from mfsmc_jax.report.claim import Check, Claim, ClaimResult, missing
from mfsmc_jax.report.markdown import Section, half, mark, num, sources
from mfsmc_jax.report.paper import ESTIMATED, PAPER_BIAS, PAPER_CF_TAU
from mfsmc_jax.report.runs import Role, Run, close_to, not_diverged
from mfsmc_jax.report.statistics import mean_ci

FIG1_TARGET = -PAPER_CF_TAU * PAPER_BIAS  # rad: the paper's -0.01
FIG1_TOL = 0.005  # rad: half the claimed offset

CLAIM = Claim(
    "fig1",
    "g",
    "Fig. 1 on its own flight: PID angles settle near -0.01 rad, estimates to zero",
    "4.3, Fig. 1",
    "For the results of the PID controller (Fig. 1), the three Euler angles settle to -0.01 rad "
    "[...]. State estimation results (Fig. 1) show that the estimated values for the Euler angles "
    "are driven to zero",
    "The default 10 s flight (references constant from 8.5 s on), PID, the paper's conditions: "
    "for each angle the true error at 10 s AND its RMS over [8.5, 10] s within "
    f"{FIG1_TOL} rad of -0.01 rad (0.01 in size), the estimated errors' RMS over the window at "
    f"most {FIG1_TOL} rad, the grid point stable; at the default drag and over the drag "
    "coefficients of the sweep.",
    f"Fig. 1's tail within ±{FIG1_TOL * 1e3:g} mrad of -10 mrad (claim (g))",
)

ROLES = (Role("fig1", "PID on the default flight (against plant.kt)", ("pid",), (), ESTIMATED, hover=False),)


def groups(run: Run) -> list[dict]:
    """PID flights by drag coefficient: window RMS, final value and estimate RMS per angle."""
    t = run.law("pid")
    pos = run.table.index.get_indexer(t.index)
    kt = run.value("plant.kt")[pos]
    out = []
    for k in sorted(set(kt)):
        g = cast(pd.DataFrame, t[kt == k])
        ok = not_diverged(g)
        gst = group_stability(g["status"])
        row = {"kt": float(k), "n": len(g), "n_ok": len(ok), "status": gst.status, "group": gst}
        for a in ANGLES:
            row[f"fin_{a}"] = mean_ci(ok[f"final_{a}"])
            row[f"rms_{a}"] = mean_ci(ok[f"rms_{a}"])
            row[f"est_{a}"] = mean_ci(ok[f"rms_est_{a}"])
        row["angle_ok"] = {a: angle_ok(row[f"fin_{a}"].mean, row[f"rms_{a}"].mean) for a in ANGLES}
        row["est_ok"] = bool(max(row[f"est_{a}"].mean for a in ANGLES) <= FIG1_TOL)
        row["match"] = row["status"] == "stable" and all(row["angle_ok"].values()) and row["est_ok"]
        out.append(row)
    return out


def angle_ok(final: float, rms: float) -> bool:
    """The value at the end and the window RMS both within FIG1_TOL of the paper's offset."""
    return bool(
        np.isfinite(final)
        and np.isfinite(rms)
        and abs(final - FIG1_TARGET) <= FIG1_TOL
        and abs(rms - abs(FIG1_TARGET)) <= FIG1_TOL
    )


def evaluate(runs: dict[str, Run]) -> ClaimResult:
    claim = CLAIM
    run = runs.get("fig1")
    if run is None:
        return missing(claim, "fig1")
    s, x = Section(), Section()
    gs = groups(run)
    m = run.sweep.params.metrics
    end = run.sweep.config.duration
    window = f"[{num(float(m.eval_start))}, {num(end)}] s"
    s.text(
        f"Data: {sources([run])}; PID on the default trajectory, {num(end)} s flights; "
        f"'at {num(end)} s' = true error at the last tick, 'window RMS' = RMS of the true error "
        f"over {window}; est. = RMS of the estimated error over the same window."
    )
    rows = []
    for g in gs:
        cells = [num(g["kt"])]
        for a in ANGLES:
            cells += [num(g[f"fin_{a}"].mean), num(g[f"rms_{a}"].mean), half(g[f"rms_{a}"])]
        cells += [num(max(g[f"est_{a}"].mean for a in ANGLES)), g["group"].text(), mark(g["match"])]
        rows.append(cells)
    header = ["kt [kg/s]"]
    for a in ANGLES:
        header += [f"{DOF_SYMBOL[a]} at {num(end)} s", f"{DOF_SYMBOL[a]} window RMS", "±"]
    header += ["est. RMS max [rad]", "class", "Fig. 1 reproduced"]
    s.table(
        "g1",
        f"PID tail on the default flight against the drag coefficient (means over seeds; "
        f"'reproduced': every angle at the end and in window RMS within {FIG1_TOL} rad of "
        f"-0.01 rad, estimates' RMS <= {FIG1_TOL} rad, class stable)",
        header,
        rows,
    )
    base_kt = float(default_params().plant.kt)
    at = [g for g in gs if close_to(g["kt"], base_kt)]
    checks: list[Check] = []
    if at:
        g = at[0]
        for a in ANGLES:
            checks.append(
                Check(
                    f"{DOF_SYMBOL[a]} settles near -0.01 rad at the default drag (kt = {num(base_kt)}): "
                    f"{num(g[f'fin_{a}'].mean, 3)} rad at {num(end)} s, window RMS "
                    f"{num(g[f'rms_{a}'].mean, 3)} rad ({g['group'].text()})",
                    g["status"] == "stable" and g["angle_ok"][a],
                )
            )
        worst = max(g[f"est_{a}"].mean for a in ANGLES)
        checks.append(
            Check(
                f"the estimates are driven to zero: largest estimated-error RMS over {window} is "
                f"{num(worst, 3)} rad (<= {FIG1_TOL})",
                g["est_ok"],
            )
        )
    else:
        checks.append(Check(f"the default drag kt = {num(base_kt)} is in the sweep", None))
    good = [num(g["kt"]) for g in gs if g["match"]]
    if len(gs) > 1:
        x.text(
            "Drag range: Fig. 1 is reproduced at kt = "
            + (", ".join(good) if good else "none")
            + f" of {', '.join(num(g['kt']) for g in gs)} kg/s. Per angle (its value at the end and "
            "window RMS within the tolerance): "
            + "; ".join(
                f"{DOF_SYMBOL[a]} at kt = {', '.join(num(g['kt']) for g in gs if g['angle_ok'][a]) or 'none'}"
                for a in ANGLES
            )
            + "; estimates within the tolerance at kt = "
            + (", ".join(num(g["kt"]) for g in gs if g["est_ok"]) or "none")
            + "."
        )
    x.text(
        "Why roll and pitch can miss it: with translational drag the accelerometer's angle lags "
        "the true tilt by c / (s + c), c = kt / m (0.58 /s at the defaults), and the "
        "complementary filter passes that lag into the estimate; the PID drives the ESTIMATE to "
        "its reference, so after the manoeuvres the true angle is left off by a tail that "
        "decays with the closed loop's slowest visible pole pair (at the defaults "
        "-0.216 ± 0.686j rad/s, time constant 4.6 s; benchmarks/roll_tail.py fits the tail to it), not with the "
        "estimator's zeros (-0.29 ± 0.71j, 3.4 s: zeros shape how much of the reference reaches "
        "that pair, they carry no decay of their own). More drag shortens the lag and "
        "shrinks the tail; the value at 10 s and the window RMS differ where the tail still "
        "moves within the window."
    )
    key = ""
    if at:
        g = at[0]
        key = (
            "kt = 0.25: φ/θ/ψ at 10 s = "
            + "/".join(num(g[f"fin_{a}"].mean, 2) for a in ANGLES)
            + " rad vs -0.01"
            + (f"; reproduced at kt = {', '.join(good)}" if len(gs) > 1 and good else "")
        )
    return ClaimResult(claim, checks, s.blocks, x.blocks, [run], key, data={"groups": gs})


figure = None
