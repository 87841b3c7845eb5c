"""Claim (f): MFSMC can approach or exceed PID, in RMS tracking errors, without the tuning.

Reading: under the paper's conditions (role ``pid_vs_mfsmc``, every law on the same noise), the
mean RMS true tracking error of each MFSMC law is at most :data:`APPROACH_RATIO` times PID's (the
upper bound of the 95% paired bootstrap interval of the ratio of means, over the flight ids where
neither law diverged) in every controlled DOF, and the law diverges in at most
:data:`DIVERGED_MAX` of its flights. The PID is the package default (loop-shaped on the loop it
closes, ``controllers.pid_design``) and, where ``pid_vs_mfsmc:hover_thrust`` is given, also the
PID a designer would accept in altitude (below). The same section's hardware observation (MFSMC
better in altitude, PID better in roll and pitch) is shown for comparison, not in the verdict.

Shown where their folders are given (in the verdict only where said):

* ``pid_vs_mfsmc:pole_placement``: the first release's pole-placement PID on the same flights
  (a second PID row and its ratios), and which of the ratio conclusions change between the two
  PIDs;
* ``pid_vs_mfsmc:hover_thrust`` (IN the verdict): the PID a designer would accept in altitude
  (``controllers.pid_design.HOVER_THRUST_Z``, the margin-respecting altitude gains that best
  reject a 15% hover-thrust mismatch; the other channels the default's) on the same flights: a
  PID row, its ratios (Table f5) and one check per law and DOF with the same bound
  :data:`APPROACH_RATIO` (fixed before its data were seen, as the others);
* ``pid_vs_mfsmc:mass`` and ``pid_vs_mfsmc:mass-hover_thrust``: the same laws with the true mass
  drawn in [0.85, 1.2] x nominal (same draws and noise per flight), against both PIDs (Table f6);
* ``pid_vs_mfsmc:tune-<law>``: each law tuned by ``mfsmc-jax tune`` with the same budget and
  cost (``sweeps/paper/tune/pid_vs_mfsmc.toml``): the tuning effort (flights to 90% of the
  improvement) and the starting and tuned gains' cost and RMS on held-out flights.

Figure: the empirical distribution (ECDF) of each DOF's RMS error per law, from the evaluator's
values.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import cast

import numpy as np
import pandas as pd

from mfsmc_jax.controllers.pid_design import HOVER_THRUST_Z, design_margins, pole_placement_pid
from mfsmc_jax.names import DOF_SYMBOL, DOF_UNIT, DOFS
from mfsmc_jax.params import replace_path
from mfsmc_jax.plotting.common import law_style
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
    "most 25% above PID's (upper 95% bound of the ratio) in every controlled DOF, against the "
    "default PID and against the PID with the altitude gains a designer would accept against a "
    "hover-thrust mismatch (pid_design.HOVER_THRUST_Z, where its sweep is given). The same "
    "section's HARDWARE observation (MFSMC better in altitude, PID better in roll and pitch) "
    "is shown for comparison but is not part of the verdict.",
    f"'approach or exceed' = upper 95% bound of MFSMC/PID <= {APPROACH_RATIO:g}",
)

POLE_PLACEMENT = "pid (pole placement)"  # the second PID row's label
HOVER_THRUST = "pid (hover-thrust z)"  # the accepted altitude PID's row
TUNED_LAWS = ("pid", "mfsmc_input", "mfsmc_state")


def _tune_role(law: str) -> str:
    return f"pid_vs_mfsmc:tune-{law}"


ROLES = (
    Role("pid_vs_mfsmc", "PID and both MFSMC laws, paper conditions", ("pid",), (), ESTIMATED),
    Role(
        "pid_vs_mfsmc:pole_placement",
        "the first release's pole-placement PID on the same flights",
        ("pid",),
        (),
        ESTIMATED,
        verdict=False,
    ),
    Role(
        "pid_vs_mfsmc:hover_thrust",
        "the PID with the altitude gains a designer would accept (pid_design.HOVER_THRUST_Z), same flights",
        ("pid",),
        (),
        ESTIMATED,
    ),
    Role(
        "pid_vs_mfsmc:mass",
        "PID and both MFSMC laws with the true mass drawn in [0.85, 1.2] x nominal",
        ("pid",),
        (),
        ESTIMATED,
        verdict=False,
    ),
    Role(
        "pid_vs_mfsmc:mass-hover_thrust",
        "the hover-thrust altitude PID on the mass-uncertain flights",
        ("pid",),
        (),
        ESTIMATED,
        verdict=False,
    ),
    *(
        Role(
            _tune_role(law),
            f"{law} tuned by CMA-ES on the paper's conditions (tuning effort, held-out flights)",
            (law,),
            (),
            ESTIMATED,
            kind="tune",
            verdict=False,
        )
        for law in TUNED_LAWS
    ),
)


def evaluate(runs: dict[str, Run]) -> ClaimResult:
    claim = CLAIM
    run = runs.get("pid_vs_mfsmc")
    if run is None:
        return missing(claim, "pid_vs_mfsmc")
    s, x = Section(), Section()
    laws = run.laws()
    pp_run, pp_note = _pole_placement(runs, run)
    ht_run, ht_note = _hover_thrust(runs, "pid_vs_mfsmc:hover_thrust", run)
    tables = {law: run.law(law) for law in laws}
    if pp_run is not None:
        tables[POLE_PLACEMENT] = pp_run.law("pid")
    if ht_run is not None:
        tables[HOVER_THRUST] = ht_run.law("pid")
    s.text(
        f"Data: {sources([run])}; the paper's conditions, every law on the same noise (flight "
        f"ids). RMS of the true tracking errors over the whole flight; the flights that did not "
        f"diverge."
    )
    rows, rms = [], {}
    for law, t in tables.items():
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
    checks = []
    mfsmc = [l for l in laws if l != "pid"]
    for law in mfsmc:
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
    found = _ratios(run.law("pid"), {law: run.law(law) for law in mfsmc})
    rrows = [[law, DOF_SYMBOL[d], *_ratio_cells(found[(law, d)])] for law in mfsmc for d in DOFS]
    ratios = {k: v[1] for k, v in found.items()}
    for law in mfsmc:
        for d in DOFS:
            _, r, lo, hi, ok, _ = found[(law, d)]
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
    if pp_note:
        s.text(pp_note)
    if pp_run is not None:
        old_found = _ratios(pp_run.law("pid"), {law: run.law(law) for law in mfsmc})
        s.table(
            "f3",
            "the same ratios against the first release's pole-placement PID (same flights; not in "
            "the verdict)",
            ["law", "DOF", "pairs", "ratio", "CI low", "CI high", "approaches or exceeds"],
            [[law, DOF_SYMBOL[d], *_ratio_cells(old_found[(law, d)])] for law in mfsmc for d in DOFS],
        )
        s.text(_what_changed(found, old_found, mfsmc))
    if ht_note:
        s.text(ht_note)
    ht_found = {}
    if ht_run is not None:
        ht_found = _ratios(ht_run.law("pid"), {law: run.law(law) for law in mfsmc})
        s.table(
            "f5",
            "the same ratios against the PID with the accepted altitude gains (same flights; in the "
            f"verdict: upper bound <= {APPROACH_RATIO:g})",
            ["law", "DOF", "pairs", "ratio", "CI low", "CI high", "approaches or exceeds"],
            [[law, DOF_SYMBOL[d], *_ratio_cells(ht_found[(law, d)])] for law in mfsmc for d in DOFS],
        )
        for law in mfsmc:
            for d in DOFS:
                _, r, lo, hi, ok, _ = ht_found[(law, d)]
                checks.append(
                    Check(
                        f"{law} RMS {DOF_SYMBOL[d]} / PID with the accepted altitude gains: {num(r, 3)} "
                        f"[{num(lo, 3)}, {num(hi, 3)}] (upper bound <= {APPROACH_RATIO:g})",
                        ok,
                    )
                )
        s.text(_per_dof(ht_found, mfsmc))
    _mass(runs, run, mfsmc, s)
    _tuning(runs, s)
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
        "Caveat: the PID gains are the package's loop-shaped design (controllers.pid_design: the "
        "fastest crossover with phase margin >= 45 deg, gain margins >= 6 dB both ways and no mode "
        "slower than 5 s on the loop the PID closes, estimator included), not the paper's "
        "unpublished, hand-tuned gains. Margins are not RMS: the tuned rows above show how much "
        "each law gains from tuning on these flights."
    )
    key = ", ".join(
        f"{DOF_SYMBOL[d]} {num(ratios[('mfsmc_state', d)], 2)}" for d in DOFS if ("mfsmc_state", d) in ratios
    )
    key = f"mfsmc_state/PID RMS ratio: {key}" if key else ""
    if key and ("mfsmc_state", "z") in ht_found:
        key += f"; z {num(ht_found[('mfsmc_state', 'z')][1], 2)} against the accepted altitude PID"
    extra = [
        r
        for r in (pp_run, ht_run, runs.get("pid_vs_mfsmc:mass"), runs.get("pid_vs_mfsmc:mass-hover_thrust"))
        if r
    ]
    used = [run] + extra + [r for _, r in _tuned(runs)]
    return ClaimResult(claim, checks, s.blocks, x.blocks, used, key, data={"laws": list(tables), "rms": rms})


def _tuned(runs: dict[str, Run]) -> list[tuple[str, Run]]:
    """(law, run) of the tune folders given, in TUNED_LAWS order."""
    return [(law, runs[_tune_role(law)]) for law in TUNED_LAWS if _tune_role(law) in runs]


def _pole_placement(runs: dict[str, Run], main: Run) -> tuple[Run | None, str]:
    """The pole-placement run when it is given and flies the same flights as the main sweep."""
    pp = runs.get("pid_vs_mfsmc:pole_placement")
    if pp is None:
        return None, ""
    problems = []
    if pp.sweep.params.pid != pole_placement_pid(pp.sweep.params.model):
        problems.append('its PID gains are not the pole placement (set pid.design = "pole_placement")')
    if (pp.sweep.seed, pp.sweep.seeds) != (main.sweep.seed, main.sweep.seeds):
        problems.append(f"its seeds ({pp.sweep.seeds} from {pp.sweep.seed}) are not the main sweep's")
    if problems:
        return None, f"`{pp.label}` is not used: " + "; ".join(problems) + "."
    return pp, (
        f"Second PID row: `{pp.label}`, the first release's pole-placement PID on the same flights "
        f"(same seeds and noise)."
    )


def _hover_thrust(runs: dict[str, Run], role: str, main: Run) -> tuple[Run | None, str]:
    """The run of ``role`` when it is given, flies the accepted altitude gains
    (``HOVER_THRUST_Z``) with ``main``'s other channels, and the same flights as ``main``."""
    ht = runs.get(role)
    if ht is None:
        return None, ""
    problems = []
    mine, theirs = ht.sweep.params.pid, main.sweep.params.pid
    if mine.z != HOVER_THRUST_Z:
        problems.append("its altitude gains are not pid_design.HOVER_THRUST_Z")
    if mine._replace(z=theirs.z) != theirs:
        problems.append(f"its roll, pitch or yaw gains differ from `{main.label}`'s")
    if (ht.sweep.seed, ht.sweep.seeds) != (main.sweep.seed, main.sweep.seeds):
        problems.append(f"its seeds ({ht.sweep.seeds} from {ht.sweep.seed}) are not `{main.label}`'s")
    if problems:
        return None, f"`{ht.label}` is not used: " + "; ".join(problems) + "."
    return ht, (
        f"PID with the accepted altitude gains: `{ht.label}`, the default PID with its altitude channel "
        f"replaced by pid_design.HOVER_THRUST_Z (kp {num(HOVER_THRUST_Z.kp, 3)} N/m, ki "
        f"{num(HOVER_THRUST_Z.ki, 3)} N/(m s), kd {num(HOVER_THRUST_Z.kd, 3)} N s/m: integral time "
        f"{num(HOVER_THRUST_Z.kp / HOVER_THRUST_Z.ki, 2)} s), the margin-respecting altitude PID that "
        f"best rejects a 15% hover-thrust mismatch (docs/model.md §5.2; it does not meet the "
        f"designer's criteria, no PID within the margins does), on the same flights."
    )


def _per_dof(found: dict, laws) -> str:
    """Per DOF: does "MFSMC can approach or exceed PID" hold for every MFSMC law?"""
    parts = []
    for d in DOFS:
        oks = [found[(law, d)][4] for law in laws]
        word = "holds" if all(oks) else ("does not hold" if not any(oks) else "holds for some laws")
        rs = ", ".join(f"{law} {num(found[(law, d)][1], 3)}" for law in laws)
        parts.append(f"{DOF_SYMBOL[d]}: {word} ({rs})")
    return (
        "Against the PID with the accepted altitude gains, 'MFSMC can approach or exceed PID' "
        + "; ".join(parts)
        + "."
    )


def _mass(runs: dict[str, Run], main: Run, laws, s: Section) -> None:
    """Table f6: the ratios under mass uncertainty against both PIDs (shown, not in the verdict)."""
    mass = runs.get("pid_vs_mfsmc:mass")
    if mass is None:
        return
    ht, note = _hover_thrust(runs, "pid_vs_mfsmc:mass-hover_thrust", mass)
    if note and ht is None:
        s.text(note)
    column = "plant.mass_scale"
    if ht is not None and column in mass.table and column in ht.table:
        a = mass.law("pid").set_index("flight")[column]
        b = ht.law("pid").set_index("flight")[column]
        if not np.array_equal(a.sort_index().to_numpy(), b.sort_index().to_numpy()):
            s.text(f"`{ht.label}` is not used: its mass draws differ from `{mass.label}`'s.")
            ht = None
    pids = {"pid": mass.law("pid")} | ({HOVER_THRUST: ht.law("pid")} if ht is not None else {})
    others = {law: mass.law(law) for law in laws if law in mass.laws()}
    rows = []
    for name, pid in pids.items():
        found = _ratios(pid, others)
        rows += [[name, law, DOF_SYMBOL[d], *_ratio_cells(found[(law, d)])] for law in others for d in DOFS]
    span = mass.table[column].to_numpy(dtype=np.float64) if column in mass.table else np.zeros(0)
    where = f" (drawn {num(float(span.min()), 3)}-{num(float(span.max()), 3)})" if span.size else ""
    s.text(
        f"Under mass uncertainty (not in the verdict): `{mass.label}`, the true mass{where} times the "
        f"laws' nominal mass, every law on the same draws and noise; the PID's altitude integrator "
        f"starts at the nominal hover thrust (no trim)."
    )
    s.table(
        "f6",
        "ratios of mean RMS errors MFSMC / PID with the true mass uncertain, against the default PID and "
        "the PID with the accepted altitude gains (not in the verdict)",
        ["PID", "law", "DOF", "pairs", "ratio", "CI low", "CI high", "approaches or exceeds"],
        rows,
    )


def _ratios(pid: pd.DataFrame, others: dict[str, pd.DataFrame]) -> dict:
    """(law, dof) -> (pairs, ratio, lo, hi, approaches, ids) of mean RMS law / PID over the flight
    ids where neither diverged (95% paired bootstrap); ``ids``: the flight ids both flew (the
    others, ``ids - pairs``, have a diverged flight)."""
    out = {}
    for law, t in others.items():
        pr = pid.merge(t, on="flight", suffixes=("_p", "_m"))
        ids = len(pr)
        pr = pr[~pr["diverged_p"].astype(bool) & ~pr["diverged_m"].astype(bool)]
        for d in DOFS:
            r, lo, hi = ratio_ci(pr[f"rms_{d}_m"], pr[f"rms_{d}_p"])
            ok = bool(np.isfinite(hi) and hi <= APPROACH_RATIO) if len(pr) > 1 else None
            out[(law, d)] = (len(pr), r, lo, hi, ok, ids)
    return out


def _ratio_cells(v) -> list:
    n, r, lo, hi, ok, ids = v
    left = f", {ids - n} ({(ids - n) / ids:.1%}) with a diverged flight" if ids else ""
    return [f"{n} of {ids}{left}", num(r), num(lo), num(hi), mark(ok)]


def _what_changed(new: dict, old: dict, laws) -> str:
    """Which (law, DOF) conclusions differ between the two PIDs: "approaches or exceeds" and
    "better than PID" (ratio below 1)."""
    flips = []
    for law in laws:
        for d in DOFS:
            a, b = old[(law, d)], new[(law, d)]
            if a[4] != b[4]:
                flips.append(
                    f"{law} {DOF_SYMBOL[d]}: approaches or exceeds PID {mark(a[4])} -> {mark(b[4])} "
                    f"(ratio {num(a[1], 3)} -> {num(b[1], 3)})"
                )
            elif (a[1] < 1) != (b[1] < 1):
                word = lambda r: "lower" if r < 1 else "higher"  # noqa: E731
                flips.append(
                    f"{law} {DOF_SYMBOL[d]}: RMS {word(a[1])} than PID -> {word(b[1])} "
                    f"(ratio {num(a[1], 3)} -> {num(b[1], 3)})"
                )
    if not flips:
        return "Against the pole-placement PID the same conclusions hold in every DOF (Table f3 against f2)."
    return (
        "What changed from the pole-placement PID (Table f3) to the loop-shaped PID (Table f2): "
        + "; ".join(flips)
        + "."
    )


def _mean(t: pd.DataFrame, column: str) -> float:
    return float(np.mean(t[column].to_numpy(dtype=np.float64))) if len(t) else math.nan


def _tuning(runs: dict[str, Run], s: Section) -> None:
    """The tuning-effort table, from the tune folders given."""
    given = _tuned(runs)
    if not given:
        return
    rows = []
    budgets = set()
    held: dict[tuple[str, str], pd.DataFrame] = {}
    for law, r in given:
        m = r.manifest
        budgets.add((m.get("budget"), m.get("flights_per_candidate")))
        h = r.table
        start = cast(pd.DataFrame, h[h["gains"].to_numpy() == "start"])
        tuned = cast(pd.DataFrame, h[h["gains"].to_numpy() == "tuned"])
        held[(law, "start")], held[(law, "tuned")] = start, tuned
        unstable = [int(np.sum(t["status"].to_numpy() == "unstable")) for t in (start, tuned)]
        rows.append(
            [
                law,
                len(m.get("gains", {})),
                m.get("flights_per_candidate"),
                m.get("flights_used"),
                (m.get("effort") or {}).get("90", "n/a"),
                f"{num(m.get('start_cost', math.nan))} -> {num(m.get('best_cost', math.nan))}",
                len(tuned),
                f"{num(_mean(start, 'cost'))} -> {num(_mean(tuned, 'cost'))}",
                f"{unstable[0]} -> {unstable[1]}",
                *(f"{num(_mean(start, f'rms_{d}'), 3)} -> {num(_mean(tuned, f'rms_{d}'), 3)}" for d in DOFS),
                _margins(r) if law == "pid" else "",
            ]
        )
    same = "the same budget and flights per candidate" if len(budgets) == 1 else "DIFFERENT budgets"
    s.text(
        f"Tuning effort: each law's own gains tuned by `mfsmc-jax tune` (CMA-ES, {same}, the same "
        f"cost: weighted true RMS, saturation, chattering, instability penalties), on flights of "
        f"the paper's conditions; then the starting and the tuned gains flown on held-out flights "
        f"(other noise). 'flights to 90%': flights flown when the best cost had made 90% of the "
        f"search's whole improvement."
    )
    s.table(
        "f4",
        "tuning with the same budget and cost: effort, cost on the tuning flights, and the starting "
        "-> tuned gains on held-out flights (mean cost, mean RMS per DOF)",
        [
            "law",
            "gains",
            "flights/candidate",
            "flights used",
            "flights to 90%",
            "cost (tuning)",
            "held-out flights",
            "cost (held out)",
            "unstable (held out)",
            *(f"RMS {DOF_SYMBOL[d]} [{DOF_UNIT[d]}]" for d in DOFS),
            "PID phase margin z / φ / ψ [deg]",
        ],
        rows,
    )
    s.text(
        "The phase margins are those of the PID's design model (controllers.pid_design, estimator "
        "and delays included; 'unstable' where that linear loop is): a cost of RMS on nominal "
        "flights does not ask for margins."
    )
    tuned_pid, laws = held.get(("pid", "tuned")), [law for law, _ in given if law != "pid"]
    seeds = {(r.sweep.seed, r.sweep.seeds) for _, r in given}
    if tuned_pid is not None and laws and len(seeds) == 1:
        parts = []
        for law in laws:
            base = held[(law, "start")]
            lower = [DOF_SYMBOL[d] for d in DOFS if _mean(tuned_pid, f"rms_{d}") < _mean(base, f"rms_{d}")]
            higher = [DOF_SYMBOL[d] for d in DOFS if DOF_SYMBOL[d] not in lower]
            parts.append(
                f"against {law} at its default gains, the tuned PID has lower RMS in "
                f"{', '.join(lower) or 'no DOF'} and higher in {', '.join(higher) or 'no DOF'}"
            )
        s.text(
            "On the held-out flights (the same flights for every law: same seeds and noise): "
            + "; ".join(parts)
            + "."
        )


def _margins(run: Run) -> str:
    """Phase margins z / phi / psi of the PID's starting and tuned gains on its design model."""
    params = run.sweep.params
    out = []
    for which in ("start", "tuned"):
        p = params
        for path, g in (run.manifest.get("gains") or {}).items():
            p = replace_path(p, path, float(g[which]))
        m = design_margins(p, control_rate=run.sweep.config.control_rate)
        out.append(
            " / ".join(num(m[d].phase_margin, 2) if m[d].stable else "unstable" for d in ("z", "phi", "psi"))
        )
    return " -> ".join(out)


def figure(result: ClaimResult, folder: Path) -> Path | None:
    """ECDF of the RMS error of each DOF, one line per law (the flights that did not diverge)."""
    if "rms" not in result.data:
        return None
    from matplotlib.ticker import MaxNLocator

    laws, rms = result.data["laws"], result.data["rms"]
    fig = new_figure(7.6, 5.0)
    axes = fig.subplots(2, 2, sharey=True).ravel()
    for ax, dof in zip(axes, DOFS):
        for i, law in enumerate(laws):  # near-equal laws: each its own dash and marker
            v = np.sort(rms[(law, dof)])
            y = np.arange(1, v.size + 1) / max(v.size, 1)
            ax.plot(
                v, y, drawstyle="steps-post", label=law if dof == DOFS[0] else None, **law_style(i, len(laws))
            )
        ax.set_xlim(left=0)
        ax.xaxis.set_major_locator(MaxNLocator(4))
        ax.ticklabel_format(axis="x", style="sci", scilimits=(-2, 3))
        ax.tick_params(labelsize=8)
        ax.set_xlabel(f"RMS {DOF_SYMBOL[dof]} [{DOF_UNIT[dof]}]", fontsize=9)
        ax.grid(alpha=0.3)
    for ax in axes[::2]:
        ax.set_ylabel("ECDF", fontsize=9)
    fig.legend(loc="outside lower center", ncols=len(laws), fontsize=8, frameon=False)
    return save(fig, folder, CLAIM.key)
