"""How robust the report's conclusions are to the constants that are not the paper's.

The claims' verdicts are computed at one point of the model; several of its constants are ours
(docs/model.md, constants table): the drag coefficient, the differentiator's bound, the noise
scale, the rotational damping, and the paper's own rotor lag and filter τ, whose real values are
uncertain. For each claim (a :class:`Target`) and each such constant (an :class:`Unknown`), a
robustness sweep (role ``robust:<claim>.<unknown>``, ``sweeps/paper/robust/``) is the claim's main
sweep, reduced in seeds and grid, with one more grid axis: the constant, the others at their
defaults (one at a time).

Reuse of the verdict. Each value ``v`` of the constant's axis is cut out of the robustness
folder as a run of the claim's MAIN role (:func:`at_value`), with the constant's column set back
to its default, so that the claim reads the flights as flown at its nominal constants while the
plant, sensors or estimator had ``v``; the claim module's own ``evaluate`` then gives the checks
and verdict at ``v``: the same code, the same tolerances, nothing re-implemented. (Where the claim
itself predicts from the constant, e.g. claim (a)'s -τ·b, it thus tests its stated value, -0.01 rad,
not a prediction moved with ``v``.) The verdict at the defaults comes from the drag sweep, which
holds the default drag; a claim whose main sweep has the constant as a grid axis itself (claim
(g) and the drag) is read from that sweep.

Summary per claim: the verdict at the defaults; per constant the values tested, the interval
of them (around the default) over which the verdict stays the defaults' one, and the nearest value
that flips it, with the new verdict and which checks changed. The reduced seeds make some checks
(confidence intervals) weaker than in the claim's own section: the defaults' verdict here is
shown beside the claim's, and a difference is stated.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from types import ModuleType

import numpy as np
import pandas as pd

from mfsmc_jax.params import default_params, get_path, replace_path
from mfsmc_jax.report import claims as registry
from mfsmc_jax.report.claim import NOT_EVALUATED, ClaimResult
from mfsmc_jax.report.markdown import Section, md_table, num
from mfsmc_jax.report.runs import Role, Run, close_to


@dataclasses.dataclass(frozen=True)
class Unknown:
    short: str
    path: str
    label: str  # with its unit
    source: str  # where the default comes from (docs/model.md's table)


UNKNOWNS: dict[str, Unknown] = {
    u.short: u
    for u in (
        Unknown("kt", "plant.kt", "drag kt [kg/s]", "another vehicle's model"),
        Unknown("L", "estimator.smd_L", "differentiator bound L [m/s³]", "our choice"),
        Unknown("noise", "sensors.noise_scale", "noise scale", "datasheets, read as sigmas"),
        Unknown("tau_a", "actuator.tau", "rotor lag [s]", "the paper, sec. 4.2"),
        Unknown("cf_tau", "estimator.cf_tau", "filter τ [s]", "the paper, sec. 4.1"),
        Unknown(
            "kr_lin",
            "plant.kr_lin",
            "roll/pitch rate damping [N m s]",
            "RotorPy's rotor drag (0: the paper's model)",
        ),
    )
}
ALL = tuple(UNKNOWNS)


@dataclasses.dataclass(frozen=True)
class Target:
    """A claim whose verdict is re-evaluated: its key, the main role a robustness folder stands in
    for, and the constants that enter it (the differentiator bound does not enter a PID flight)."""

    claim: str
    main: str
    unknowns: tuple[str, ...]


TARGETS = (
    Target("pid_offset", "pid_offset", ("kt", "noise", "tau_a", "cf_tau", "kr_lin")),
    Target("mfsmc_pair", "mfsmc_pair", ALL),
    Target("mfsmc_offset", "mfsmc_offset", ALL),
    Target("lambda", "lambda:delay", ALL),
    Target("hosm", "hosm", ALL),
    Target("pid_vs_mfsmc", "pid_vs_mfsmc", ALL),
    Target("fig1", "fig1", ("kt", "noise", "tau_a", "cf_tau", "kr_lin")),
)


def role_name(target: Target, unknown: str) -> str:
    return f"robust:{target.claim}.{unknown}"


def _roles() -> dict[str, Role]:
    out = {}
    for t in TARGETS:
        main = registry.ROLES[t.main]
        for u in t.unknowns:
            path = UNKNOWNS[u].path
            name = role_name(t, u)
            out[name] = dataclasses.replace(
                main,
                name=name,
                purpose=f"robustness of claim {t.claim} to {UNKNOWNS[u].label}",
                axes=tuple(dict.fromkeys(main.axes + (path,))),
            )
    return out


# The joint sample: JOINT worlds, each a draw of every unknown from its plausible range (written
# into sweeps/paper/robust/<claim>.joint<k>.toml by hand from the generator in docs/robustness.md),
# for the claims whose one-at-a-time lines moved most.
JOINT = 4
JOINT_TARGETS = ("lambda", "pid_vs_mfsmc", "fig1")


def joint_name(claim: str, k: int) -> str:
    return f"robust:{claim}.joint{k}"


def _joint_roles() -> dict[str, Role]:
    out = {}
    for t in TARGETS:
        if t.claim not in JOINT_TARGETS:
            continue
        main = registry.ROLES[t.main]
        for k in range(JOINT):
            name = joint_name(t.claim, k)
            out[name] = dataclasses.replace(
                main, name=name, purpose=f"claim {t.claim}, joint draw {k} of the unknowns"
            )
    return out


ROLES: dict[str, Role] = {**_roles(), **_joint_roles()}


def all_roles() -> dict[str, Role]:
    """The claims' roles and the robustness roles: what the report recognises."""
    return {**registry.ROLES, **ROLES}


def _module(claim: str) -> ModuleType:
    return next(m for m in registry.MODULES if m.CLAIM.key == claim)


def at_value(run: Run, path: str, value: float, role: Role) -> Run:
    """The flights of ``run`` at ``path == value`` as a run of ``role`` (the claim's main role),
    the column set back to the sweep's base value (the default): the claim reads them as flown at
    its nominal constants."""
    table = run.table[close_to(run.table[path], value)].reset_index(drop=True)
    table = table.assign(**{path: float(get_path(run.sweep.params, path))})
    return dataclasses.replace(run, role=role, table=table)


def at_defaults(run: Run, role: Role, unknowns: Sequence[Unknown]) -> Run:
    """``run`` as a run of ``role`` with the scenario's values of ``unknowns`` set back to the
    package defaults (a joint-sample folder sets them in its [scenario]): the claim reads the
    flights as flown at its nominal constants."""
    base = default_params()
    params = run.sweep.params
    for u in unknowns:
        params = replace_path(params, u.path, float(get_path(base, u.path)))
    return dataclasses.replace(run, role=role, sweep=dataclasses.replace(run.sweep, params=params))


@dataclasses.dataclass
class Point:
    value: float
    verdict: str
    passed: list[bool | None]  # per check
    texts: list[str]


@dataclasses.dataclass
class Line:
    """One claim x one constant: the verdict at each tested value."""

    unknown: Unknown
    default: float
    points: list[Point]
    source: str  # folder label

    def holds(self, verdict: str) -> tuple[float, float]:
        """The tested interval around the default over which the verdict stays ``verdict`` (the
        default itself counts as holding it: ``(default, default)`` when its neighbours flip)."""
        vs = sorted(self.points, key=lambda p: p.value)
        lo = hi = self.default
        for p in reversed([p for p in vs if p.value < self.default]):
            if p.verdict != verdict:
                break
            lo = p.value
        for p in [p for p in vs if p.value > self.default]:
            if p.verdict != verdict:
                break
            hi = p.value
        return lo, hi

    def flips(self, verdict: str) -> list[Point]:
        """Tested values whose verdict differs from ``verdict``, nearest to the default first
        (by ratio where both are positive, else by difference)."""

        def distance(p: Point) -> float:
            if p.value > 0 and self.default > 0:
                return abs(float(np.log(p.value / self.default)))
            return abs(p.value - self.default)

        return sorted((p for p in self.points if p.verdict != verdict), key=distance)


def changed_checks(ref: Point, p: Point) -> list[int]:
    """Positions (0-based) of the checks whose outcome at ``p`` differs from ``ref``'s."""
    return [i for i, (a, b) in enumerate(zip(ref.passed, p.passed)) if a != b]


@dataclasses.dataclass
class World:
    """One joint draw: the unknowns' values in it and the claim's verdict there."""

    index: int
    values: dict[str, float]  # unknown short name -> value
    point: Point
    source: str


@dataclasses.dataclass
class ClaimRobustness:
    target: Target
    default: Point | None  # the verdict at the defaults (reduced sweep)
    lines: list[Line]
    missing: list[str]  # robustness roles not given
    worlds: list[World] = dataclasses.field(default_factory=list)

    def summary(self) -> str:
        """One cell for the summary table."""
        if self.default is None:
            return "not run" if not self.lines else "no default point"
        flips, moved = [], []
        for ln in self.lines:
            f = ln.flips(self.default.verdict)
            if f:
                flips.append(f"{ln.unknown.short} {num(f[0].value)}: {f[0].verdict}")
            elif any(changed_checks(self.default, p) for p in ln.points):
                moved.append(
                    ln.unknown.short
                    + " "
                    + ", ".join(num(p.value) for p in ln.points if changed_checks(self.default, p))
                )
        text = "verdict holds at every tested value" if not flips else "flips at " + "; ".join(flips)
        if self.worlds:
            same = sum(w.point.verdict == self.default.verdict for w in self.worlds)
            text += f"; joint draws: the defaults' verdict in {same} of {len(self.worlds)}"
        if moved:
            text += "; same verdict, other checks passing at " + "; ".join(moved)
        if self.missing:
            text += f" ({len(self.missing)} of {len(self.missing) + len(self.lines)} sweeps missing)"
        return text


def evaluate_at(module: ModuleType, main: str, run: Run) -> ClaimResult:
    return module.evaluate({main: run})


def line(target: Target, unknown: Unknown, run: Run) -> Line:
    module = _module(target.claim)
    role = registry.ROLES[target.main]
    default = float(get_path(run.sweep.params, unknown.path))
    values = sorted({float(v) for v in run.table[unknown.path]})
    pts = []
    for v in values:
        res = evaluate_at(module, target.main, at_value(run, unknown.path, v, role))
        pts.append(Point(v, res.verdict, [c.passed for c in res.checks], [c.text for c in res.checks]))
    return Line(unknown, default, pts, run.label)


def evaluate(runs: Mapping[str, Run]) -> list[ClaimRobustness]:
    """Every target's lines from the robustness folders among ``runs`` (and the claim's main
    sweep where it has the constant as a grid axis)."""
    out = []
    for t in TARGETS:
        lines, missing = [], []
        for u in t.unknowns:
            unk = UNKNOWNS[u]
            run = runs.get(role_name(t, u))
            main = runs.get(t.main)
            if run is None and main is not None and unk.path in {a.path for a in main.sweep.grid}:
                run = main
            if run is None:
                missing.append(role_name(t, u))
                continue
            lines.append(line(t, unk, run))
        default = None
        for ln in lines:
            at = [p for p in ln.points if close_to(p.value, ln.default)]
            if at and at[0].verdict != NOT_EVALUATED:
                default = at[0]
                break
        worlds = []
        module, role = _module(t.claim), registry.ROLES[t.main]
        for k in range(JOINT if t.claim in JOINT_TARGETS else 0):
            run = runs.get(joint_name(t.claim, k))
            if run is None:
                continue
            res = evaluate_at(module, t.main, at_defaults(run, role, list(UNKNOWNS.values())))
            vals = {u.short: float(get_path(run.sweep.params, u.path)) for u in UNKNOWNS.values()}
            pt = Point(float(k), res.verdict, [c.passed for c in res.checks], [c.text for c in res.checks])
            worlds.append(World(k, vals, pt, run.label))
        out.append(ClaimRobustness(t, default, lines, missing, worlds))
    return out


def _changed(a: Point, b: Point) -> str:
    """The checks whose outcome differs between two points (by position), shortened."""
    out = []
    for i, (pa, pb) in enumerate(zip(a.passed, b.passed)):
        if pa != pb:
            text = b.texts[i]
            cut = text.split(":")[0].split(" (")[0]
            out.append(f"check {i + 1} ({cut[:70]}) {'passes' if pb else 'fails' if pb is False else 'n/a'}")
    return "; ".join(out[:3]) + (f"; {len(out) - 3} more" if len(out) > 3 else "")


def render(
    results: Sequence[ClaimRobustness], claims: Sequence[ClaimResult], runs: Mapping[str, Run]
) -> list[str]:
    """The Markdown blocks of the section "How robust are these conclusions"."""
    shown = {c.claim.key: c for c in claims}
    flights, seconds = cost(runs)
    s = Section()
    s.text(
        "Each claim's own checks and verdict, re-evaluated on flights in which ONE constant that "
        "the paper does not fix (or fixes for its model, not for the vehicle) takes another "
        "plausible value, the others at their defaults (`mfsmc_jax/report/robustness.py`; "
        "sweeps `sweeps/paper/robust/`, reduced seeds and grids: docs/robustness.md). "
        "'Holds over' is the tested interval around the default with the defaults' verdict; "
        "'flips at' the nearest tested value with another verdict; 'checks changed' the values "
        "at which some check (numbered as in the claim's section) passes or fails otherwise than "
        "at the defaults, verdict changed or not. The constants' sources and "
        "plausible ranges: docs/model.md, constants table. Cost: "
        f"{flights} flights in {sum(1 for n in runs if n in ROLES)} folders, {num(seconds, 3)} s "
        "of sweep run time as recorded in their manifests (compile included)."
    )
    rows = []
    for r in results:
        c = shown.get(r.target.claim)
        name = f"({c.claim.letter}) {r.target.claim}" if c else r.target.claim
        rows.append(
            [
                name,
                c.verdict if c else "-",
                r.default.verdict if r.default else "not run",
                r.summary(),
            ]
        )
    s.text(
        "Summary\n\n"
        + md_table(
            [
                "claim",
                "verdict (its own sweeps)",
                "verdict at the defaults (robustness sweep)",
                "across the unknowns",
            ],
            rows,
        )
    )
    for r in results:
        if not r.lines:
            continue
        c = shown.get(r.target.claim)
        ref = r.default.verdict if r.default else None
        head = f"({c.claim.letter}) " if c else ""
        trows = []
        for ln in r.lines:
            vals = ", ".join(
                f"{num(p.value)}: {p.verdict} ({sum(1 for k in p.passed if k)}/{sum(1 for k in p.passed if k is not None)})"
                for p in ln.points
            )
            hold = ln.holds(ref) if ref else None
            flips = ln.flips(ref) if ref else []
            base = next((p for p in ln.points if close_to(p.value, ln.default)), r.default)
            trows.append(
                [
                    ln.unknown.label,
                    num(ln.default),
                    ln.unknown.source,
                    vals,
                    f"[{num(hold[0])}, {num(hold[1])}]" if hold else "-",
                    (
                        f"{num(flips[0].value)} ({flips[0].verdict}; "
                        + (_changed(base, flips[0]) if base else "")
                        + ")"
                    )
                    if flips
                    else "none",
                    "; ".join(
                        f"{num(p.value)}: {', '.join(str(i + 1) for i in changed_checks(r.default, p))}"
                        for p in ln.points
                        if r.default and changed_checks(r.default, p)
                    )
                    or "none",
                    f"`{ln.source}`",
                ]
            )
        s.table(
            f"r-{r.target.claim}",
            f"{head}{r.target.claim}: verdict at each tested value (checks passed / evaluated)",
            [
                "constant",
                "default",
                "source",
                "tested: verdict",
                "holds over",
                "flips at",
                "checks changed (value: check numbers)",
                "folder",
            ],
            trows,
        )
        if r.missing:
            s.text("Not run: " + ", ".join(f"`{m}`" for m in r.missing) + ".")
        if r.worlds:
            s.table(
                f"r-{r.target.claim}-joint",
                f"{head}{r.target.claim}: joint draws of every unknown (verdict; checks passed / evaluated)",
                ["draw", *(u.label for u in UNKNOWNS.values()), "verdict", "checks changed", "folder"],
                [
                    [
                        w.index,
                        *(num(w.values[u], 3) for u in UNKNOWNS),
                        f"{w.point.verdict} ({sum(1 for k in w.point.passed if k)}/"
                        f"{sum(1 for k in w.point.passed if k is not None)})",
                        (", ".join(str(i + 1) for i in changed_checks(r.default, w.point)) or "none")
                        if r.default
                        else "-",
                        f"`{w.source}`",
                    ]
                    for w in r.worlds
                ],
            )
    return s.blocks


def summary_cells(results: Sequence[ClaimRobustness]) -> dict[str, str]:
    """Claim key -> the summary table's robustness cell."""
    return {r.target.claim: r.summary() for r in results}


def cost(runs: Mapping[str, Run]) -> tuple[int, float]:
    """(flights, seconds recorded in the manifests) of the robustness folders among ``runs``."""
    rob = [r for name, r in runs.items() if name in ROLES]
    return sum(len(r.table) for r in rob), float(
        sum(float(r.manifest.get("seconds_this_run") or 0.0) for r in rob)
    )


def table_of(results: Sequence[ClaimRobustness]) -> pd.DataFrame:
    """Every (claim, constant, value) verdict as a DataFrame (for tests and notebooks)."""
    rows = [
        {"claim": r.target.claim, "unknown": ln.unknown.short, "value": p.value, "verdict": p.verdict}
        for r in results
        for ln in r.lines
        for p in ln.points
    ]
    return pd.DataFrame(rows, columns=["claim", "unknown", "value", "verdict"])
