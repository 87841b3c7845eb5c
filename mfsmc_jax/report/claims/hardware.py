"""Claim (h): the hardware pattern of the paper's section 4.4, tested in simulation under
degraded state estimation.

On the real vehicle the state-based MFSMC tracked altitude better than the PID, the PID roll and
pitch better, both poorly, and the paper blames the state estimation. This claim asks whether a
degraded estimate produces that pattern in the simulator. Each role ``hardware:<degradation>``
sweeps one documented degradation (its first grid point is the paper's simulation, the nominal):
``acc_noise`` (accelerometer noise and vibration, ``sensors.acc_sigma``), ``noise`` (every sensor,
``sensors.noise_scale``), ``bias`` (``sensors.gyro_bias_scale``) and ``rate`` (``sensors.gyro_rate``
x ``sensors.acc_rate``). No scenario key delays the angle estimate itself, so a vision-like
estimate delay is not among them.

Rule, fixed before the data were seen. At a grid point, with the two laws on the same noise
(pairs by flight id in which neither diverged, at least half the pairs), the PATTERN holds when
(1) altitude: the paired ratio of RMS z, MFSMC / PID, has its 95% bootstrap interval below 1;
(2, 3) roll, pitch: the ratio's interval above 1; (4) both poorly: each law's mean RMS roll and
pitch at least :data:`POOR_FACTOR` times its own at the nominal point. One check per degradation
sweep: the pattern holds at one of its degraded points (reported with the first such value) and
its ratios (1)-(3) do not all hold at its nominal point already (condition (4) cannot hold
there). (The first version had these as two checks; merged after the first data were seen,
because the nominal half passes whatever the degradation does and made "partly" out of no
pattern at all. The tolerances were not changed.)
"""

from __future__ import annotations

from typing import cast

import numpy as np
import pandas as pd

from mfsmc_jax.report.claim import Check, Claim, ClaimResult, missing
from mfsmc_jax.report.markdown import Section, mark, num, sources
from mfsmc_jax.report.paper import ESTIMATED
from mfsmc_jax.report.runs import Role, Run, close_to
from mfsmc_jax.report.statistics import ratio_ci

POOR_FACTOR = 2.0  # "both poorly": roll and pitch RMS at least twice the law's nominal
MFSMC = "mfsmc_state"  # the law the paper flew (4.4)

CLAIM = Claim(
    "hardware",
    "h",
    "Hardware pattern (MFSMC better in altitude, PID in roll and pitch, both poor) under degraded estimation",
    "4.4",
    "Comparing the performance of the MFSMC controller to the PID controller, the MFSMC controller "
    "does a better job tracking the desired altitude trajectory, while the PID controller performs "
    "better at tracking roll and pitch angles. Regardless of the quantitative performance metrics, "
    "neither controller yielded satisfactory tracking [...] The poor performance of both "
    "controllers suggests tracking errors can be attributed to errors in state estimation.",
    "In simulation, on the default flight with the paper's other conditions, a degraded estimate "
    "(more accelerometer or all-sensor noise, a larger gyro bias, lower inertial sensor rates) "
    "gives: RMS z ratio state-based MFSMC / PID below 1, roll and pitch ratios above 1 (95% "
    f"paired bootstrap intervals), and both laws' roll and pitch RMS at least {POOR_FACTOR:g}x "
    "their nominal; while at the nominal point the pattern is absent.",
    f"hardware pattern: ratio intervals clear of 1, 'poor' = {POOR_FACTOR:g}x nominal (claim (h))",
)

DEGRADATIONS = {
    "acc_noise": ("accelerometer noise", ("sensors.acc_sigma",)),
    "noise": ("all sensor noise", ("sensors.noise_scale",)),
    "bias": ("gyro bias", ("sensors.gyro_bias_scale",)),
    "rate": ("inertial sensor rates", ("sensors.gyro_rate", "sensors.acc_rate")),
}
ROLES = tuple(
    Role(
        f"hardware:{k}", f"PID and state MFSMC, degraded estimation: {what}", ("pid", MFSMC), axes, ESTIMATED
    )
    for k, (what, axes) in DEGRADATIONS.items()
)


def points(run: Run, axes: tuple[str, ...]) -> list[dict]:
    """Per grid point (in grid order, the nominal first): the paired ratios and the RMS means."""
    pid, mf = run.law("pid"), run.law(MFSMC)
    both = pid.merge(mf, on="flight", suffixes=("_p", "_m"))
    vals = [run.value(a)[run.table.index.get_indexer(pid.index)] for a in axes]
    by_flight = dict(zip(pid["flight"], zip(*vals)))
    keys = [by_flight[f] for f in both["flight"]]
    out = []
    for key in dict.fromkeys(tuple(map(float, v)) for v in zip(*vals)):
        sel = np.array([all(close_to(k[i], key[i]) for i in range(len(key))) for k in keys])
        g = cast(pd.DataFrame, both[sel])
        alive = cast(pd.DataFrame, g[~g["diverged_p"].astype(bool) & ~g["diverged_m"].astype(bool)])
        row = {"key": key, "n": len(g), "n_ok": len(alive)}
        for d in ("z", "phi", "theta"):
            row[f"ratio_{d}"] = (
                ratio_ci(alive[f"rms_{d}_m"], alive[f"rms_{d}_p"]) if len(alive) else (np.nan,) * 3
            )
            row[f"pid_{d}"] = float(np.mean(alive[f"rms_{d}_p"].to_numpy())) if len(alive) else np.nan
            row[f"mf_{d}"] = float(np.mean(alive[f"rms_{d}_m"].to_numpy())) if len(alive) else np.nan
        out.append(row)
    nominal = out[0]
    for row in out:
        enough = row["n_ok"] * 2 >= row["n"] and row["n_ok"] >= 2
        alt = bool(row["ratio_z"][2] < 1.0)
        att = bool(row["ratio_phi"][1] > 1.0 and row["ratio_theta"][1] > 1.0)
        poor = all(
            row[f"{law}_{d}"] >= POOR_FACTOR * nominal[f"{law}_{d}"]
            for law in ("pid", "mf")
            for d in ("phi", "theta")
        )
        row.update(
            alt=alt, att=att, poor=bool(poor), enough=enough, pattern=bool(enough and alt and att and poor)
        )
    return out


def evaluate(runs: dict[str, Run]) -> ClaimResult:
    claim = CLAIM
    used = {k: runs[f"hardware:{k}"] for k in DEGRADATIONS if f"hardware:{k}" in runs}
    if not used:
        return missing(claim, "hardware:acc_noise")
    s, x = Section(), Section()
    s.text(
        f"Data: {sources(list(used.values()))}; PID and {MFSMC} on the default flight, same noise "
        "per flight id; ratios = mean RMS of MFSMC / PID over the pairs in which neither diverged "
        "[95% paired bootstrap]; the first row of each degradation is the nominal (the paper's "
        "simulation)."
    )
    rows, checks, found, ratios = [], [], {}, {}
    for k, run in used.items():
        what, axes = DEGRADATIONS[k]
        ps = points(run, axes)
        for p in ps:
            rz, rp, rt = p["ratio_z"], p["ratio_phi"], p["ratio_theta"]
            rows.append(
                [
                    what,
                    " / ".join(num(v) for v in p["key"]),
                    f"{p['n_ok']}/{p['n']}",
                    f"{num(rz[0], 3)} [{num(rz[1], 3)}, {num(rz[2], 3)}]",
                    f"{num(rp[0], 3)} [{num(rp[1], 3)}, {num(rp[2], 3)}]",
                    f"{num(rt[0], 3)} [{num(rt[1], 3)}, {num(rt[2], 3)}]",
                    f"{num(p['pid_phi'], 3)} / {num(p['mf_phi'], 3)}",
                    mark(p["poor"]),
                    mark(p["pattern"]),
                ]
            )
        hit = [p for p in ps[1:] if p["pattern"]]
        found[k] = hit[0]["key"] if hit else None
        ratios[k] = [p["key"] for p in ps[1:] if p["enough"] and p["alt"] and p["att"]]
        nom = ps[0]
        nominal_free = not (nom["alt"] and nom["att"])
        checks.append(
            Check(
                f"{what} ({' / '.join(axes)}): the pattern appears at a degraded point"
                + (
                    f" (first at {' / '.join(num(v) for v in hit[0]['key'])})"
                    if hit
                    else " (none of " + ", ".join(" / ".join(num(v) for v in p["key"]) for p in ps[1:]) + ")"
                )
                + " and its ratios are not already there at the nominal point (MFSMC better in z: "
                f"{mark(nom['alt'])}, PID better in roll and pitch: {mark(nom['att'])})",
                bool(hit) and nominal_free,
            )
        )
    s.table(
        "h1",
        "The hardware pattern under degraded estimation (pairs not diverged / pairs; ratios "
        f"{MFSMC} / pid; 'poor': both laws' roll and pitch RMS >= {POOR_FACTOR:g}x their nominal)",
        [
            "degradation",
            "value",
            "pairs",
            "ratio z",
            "ratio φ",
            "ratio θ",
            "RMS φ pid / mfsmc [rad]",
            "poor",
            "pattern",
        ],
        rows,
    )
    hits = [k for k, v in found.items() if v is not None]
    x.text(
        "Degradations that produce the pattern: "
        + (
            ", ".join(f"{DEGRADATIONS[k][0]} (from {' / '.join(num(v) for v in found[k])})" for k in hits)
            if hits
            else "none"
        )
        + ". The ratios alone (conditions 1-3, without 'both poorly') at: "
        + (
            "; ".join(
                f"{DEGRADATIONS[k][0]} {', '.join(' / '.join(num(v) for v in key) for key in ks)}"
                for k, ks in ratios.items()
                if ks
            )
            or "none"
        )
        + ". Not tested: a delay of the angle estimate itself (no scenario key), missed samples, "
        "vibration as a coloured (not white) disturbance."
    )
    key = "pattern under: " + (
        ", ".join(DEGRADATIONS[k][0] for k in hits) if hits else "none of the degradations"
    )
    return ClaimResult(claim, checks, s.blocks, x.blocks, list(used.values()), key)


figure = None
