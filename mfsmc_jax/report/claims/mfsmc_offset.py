"""Claim (c): the MFSMC laws keep steady-state angle errors, smaller but present without bias.

Reading: the steady-state error is the true error at the end of a flight whose references have
been constant for a long time (``final_*``), for both MFSMC laws, with the paper's gyro bias
(0.01 rad/s) and without (role ``mfsmc_offset``, the default trajectory). An error is *present*
when ``|mean| >=`` :data:`PRESENT_MIN` and its 95% CI excludes 0; *reduced* when the mean without
bias is smaller in magnitude than with it. Three checks, each over every (law, angle): present
with bias, reduced without, still present without.

Explanation test: the same on a constant hover (``mfsmc_offset:hover``), where no manoeuvre is
left to settle from.

No figure.
"""

from __future__ import annotations

from typing import cast

import numpy as np
import pandas as pd

from mfsmc_jax.names import ANGLES, DOF_SYMBOL
from mfsmc_jax.report.claim import Check, Claim, ClaimResult, missing
from mfsmc_jax.report.markdown import Section, half, mark, num, sources
from mfsmc_jax.report.paper import ESTIMATED, MFSMC_LAWS, PAPER_BIAS, PAPER_CF_TAU
from mfsmc_jax.report.runs import Role, Run, close_to, not_diverged
from mfsmc_jax.report.statistics import Est, mean_ci

PRESENT_MIN = 1e-3  # an offset is "present" when |mean| >= 1 mrad and its CI excludes 0

CLAIM = Claim(
    "mfsmc_offset",
    "c",
    "MFSMC steady-state angle errors, with and without gyro bias",
    "4.3",
    "Like the PID results, the three Euler angles settle to nonzero values for the MFSMC "
    "simulation results. [...] When the simulation was run with the gyroscope bias set to "
    "zero, steady-state error for the Euler angles was reduced but still present.",
    "The steady-state error is the true error at the end of a flight whose references have "
    "been constant for a long time (final_*). Both MFSMC laws, gyro bias 0.01 rad/s and 0.",
    f"an offset is present when |mean| >= {PRESENT_MIN * 1e3:g} mrad and its 95% CI excludes 0",
)

ROLES = (
    Role(
        "mfsmc_offset",
        "both MFSMC laws, default trajectory, bias on/off",
        MFSMC_LAWS,
        ("sensors.gyro_bias_scale",),
        ESTIMATED,
        hover=False,
    ),
    Role(
        "mfsmc_offset:hover",
        "both MFSMC laws, hover, bias on/off",
        MFSMC_LAWS,
        ("sensors.gyro_bias_scale",),
        ESTIMATED,
        hover=True,
    ),
)


def offset_rows(run: Run) -> dict[tuple[str, str], tuple[Est, Est]]:
    """(law, angle) -> (with the paper's bias, without bias) final-error estimates."""
    scale = run.value("sensors.gyro_bias_scale")
    base = run.value("sensors.gyro_bias_phi")
    out = {}
    for law in MFSMC_LAWS:
        t = run.law(law)
        p = run.table.index.get_indexer(t.index)
        on = not_diverged(cast(pd.DataFrame, t[close_to(scale[p] * base[p], PAPER_BIAS)]))
        off = not_diverged(cast(pd.DataFrame, t[close_to(scale[p], 0.0)]))
        for a in ANGLES:
            out[(law, a)] = (mean_ci(on[f"final_{a}"]), mean_ci(off[f"final_{a}"]))
    return out


def present(e: Est) -> bool:
    return bool(np.isfinite(e.mean) and abs(e.mean) >= PRESENT_MIN and e.excludes_zero())


def _offset_table(sec: Section, tid: str, caption: str, rows: dict) -> None:
    out = []
    for (law, a), (on, off) in rows.items():
        out.append(
            [
                law,
                DOF_SYMBOL[a],
                num(on.mean),
                half(on),
                num(off.mean),
                half(off),
                mark(present(on)),
                mark(present(off)),
                mark(abs(off.mean) < abs(on.mean)),
            ]
        )
    sec.table(
        tid,
        caption,
        [
            "law",
            "angle",
            "with bias [rad]",
            "±",
            "without bias [rad]",
            "±",
            "present with",
            "present without",
            "reduced",
        ],
        out,
    )


def last_reference_change(params) -> float:
    """The time after which every reference of the trajectory is constant [s]."""
    t = 0.0
    for d in params.trajectory:
        for c in d.steps:
            t = max(t, float(c.t0) + float(c.duration))
        for c in d.ramps:
            t = max(t, float(c.t1) + float(c.blend))
        for c in d.sines:
            t = max(t, float(c.t1))
    return t


def evaluate(runs: dict[str, Run]) -> ClaimResult:
    claim = CLAIM
    run = runs.get("mfsmc_offset")
    if run is None:
        return missing(claim, "mfsmc_offset")
    s, x = Section(), Section()
    rows = offset_rows(run)
    last = last_reference_change(run.sweep.params)
    s.text(
        f"Data: {sources([run])}; default trajectory, {num(run.sweep.config.duration)} s flights "
        f"(references constant from {num(last)} s on); final = true angle error at the end. "
        f"'Present': |mean| >= {PRESENT_MIN * 1e3:g} mrad and the 95% CI excludes 0; "
        f"'reduced': |mean without bias| < |mean with bias|."
    )
    _offset_table(
        s,
        "c1",
        "MFSMC final true angle errors with the paper's gyro bias (0.01 rad/s) "
        "and without (mean and 95% CI half-width over seeds)",
        rows,
    )
    n = len(rows)
    on = [k for k, (a, _) in rows.items() if present(a)]
    red = [k for k, (a, b) in rows.items() if abs(b.mean) < abs(a.mean)]
    off = [k for k, (_, b) in rows.items() if present(b)]
    checks = [
        Check(
            f"with bias, the angles settle to non-zero values: present in {len(on)} of {n} (law, angle)",
            len(on) == n,
        ),
        Check(f"without bias the error is reduced: in {len(red)} of {n}", len(red) == n),
        Check(f"without bias the error is still present: in {len(off)} of {n}", len(off) == n),
    ]
    hv = runs.get("mfsmc_offset:hover")
    if hv is not None:
        hrows = offset_rows(hv)
        _offset_table(
            x,
            "c2",
            f"Explanation test: the same on a constant hover "
            f"({num(hv.sweep.config.duration)} s; {sources([hv])})",
            hrows,
        )
        h_off = [k for k, (_, b) in hrows.items() if present(b)]
        ks = {k: a.mean / PAPER_BIAS for k, (a, _) in hrows.items()}
        x.text(
            f"On the hover the error without bias is present in {len(h_off)} of {len(hrows)} (law, "
            f"angle); with bias the hover offsets are {num(min(ks.values()), 3)} to "
            f"{num(max(ks.values()), 3)} times b [s] (PID: -τ = -{num(PAPER_CF_TAU)} s). "
            + (
                "So the residual error without bias on the trajectory is left over from the "
                "manoeuvres (the accelerometer-based roll and pitch estimates are wrong while the "
                "vehicle drifts sideways after a tilt, and λ = 1 settles slowly), not an offset "
                "of the law itself. The paper's trajectory, its length and its estimator are not "
                "published, so whether its residual was of this kind cannot be told."
                if not h_off
                else "So the law keeps an error without bias even on a hover."
            )
        )
    else:
        x.text("Explanation test not run (role `mfsmc_offset:hover`).")
    key = f"with bias {len(on)}/{n} present, without bias {len(off)}/{n} present, reduced {len(red)}/{n}"
    return ClaimResult(claim, checks, s.blocks, x.blocks, [r for r in (run, hv) if r], key)


figure = None
