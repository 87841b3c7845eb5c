"""The paper's simulation study, claim by claim: sweep results -> a Markdown report.

``mfsmc-jax report DIR... [--out FILE.md]`` reads sweep results folders (each with
``manifest.json`` and ``results.parquet``, as ``mfsmc-jax sweep --out DIR`` writes them),
recognises which claim of the paper each one tests, and writes one section per claim: what the
paper says (quoted, with its section), what the sweeps measured with 95% confidence intervals
over the noise seeds, a verdict decided by the rule below, and, where the numbers disagree with
the paper, which modelling choice could explain it, with the evidence of the explanation sweeps.
The shipped sweeps are ``sweeps/paper/*.toml``.

Which claim a folder tests
--------------------------
Every results folder plays one *role* (:data:`ROLES`): a claim, and optionally a variant after a
colon (``pid_offset`` is the main test of claim (a), ``pid_offset:trajectory`` an explanation
test of it). The role is read, in this order, from

1. a comment line ``# paper-claim: ROLE`` in ``DIR/sweep.toml``, the copy of the sweep config
   that ``mfsmc-jax sweep`` stores with its results (comments are not part of the sweep schema,
   so the line does not change the config or its hash, and it travels with the folder);
2. the folder's name, with the colon written as a dash (``out/paper/pid_offset-trajectory``).

The role then states what the folder must contain (controllers, grid axes, static settings such
as ``feedback = "true"``, a hover or a manoeuvring trajectory); a folder that does not is an
error, so a renamed or edited sweep cannot silently feed the wrong claim. Folders whose role is
missing are reported as "not run"; a claim without its main data is "not evaluated".

Statistics
----------
* A mean is given with the half-width of its 95% confidence interval over the flights (Student
  t with n - 1 degrees of freedom): ``mean`` and ``±``. The flights of a grid point differ only in
  their noise seed (and in any random axis).
* Paired differences (the two MFSMC laws, claim (b)) are per flight id: flight i of every law of a
  sweep flies the same noise (:mod:`mfsmc_jax.sweep`).
* Differences between grid points are unpaired (Welch t interval).
* A fraction is given as k/n with its 95% Wilson interval.
* Ratios of mean RMS errors (claim (f)) get a 95% percentile bootstrap interval over paired flight
  ids (2000 resamples, fixed seed, so the report is reproducible).
* The stability class of a flight is the ``status`` column of the results (stable, marginal,
  unstable; thresholds in the sweep's ``[sweep.classify]``, see :class:`mfsmc_jax.sweep.Classify`).
  The class of a grid point is its majority class over the seeds; a tie goes to the worse class.
* RMS and final-error statistics use the flights that did not diverge (a diverged flight's
  metrics stop at its divergence); the number left out is shown.

Verdict rule
------------
Each claim is turned into a short list of checks, each a yes/no test on the numbers with a
tolerance fixed here in advance (the constants below; they were not fitted to the results). The
verdict is **reproduced** when every check passes, **partly reproduced** when some but not all
pass, and **not reproduced** when none passes. A check whose data are missing is left out; a claim
with no evaluable check is **not evaluated**.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import shlex
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from mfsmc_jax.config import ConfigError
from mfsmc_jax.stability import SEVERITY, majority, status_counts

# --------------------------------------------------------------------------------------------
# Tolerances of the checks (fixed before looking at the results; see the module docstring)

OFFSET_REL_TOL = 0.20  # (a) measured offset within 20% of -cf_tau * b ...
OFFSET_ABS_TOL = 1e-3  # ... or within 1 mrad, whichever is larger [rad]
PRESENT_MIN = 1e-3  # (c) an offset is "present" when |mean| >= 1 mrad and its CI excludes 0
SIMILAR_REL = 0.10  # (b) "very similar": paired relative difference, whole 95% CI within +-10%
AGREE_MIN = 0.90  # (b) the two laws give the same stability class in >= 90% of paired flights
APPROACH_RATIO = 1.25  # (f) "approach or exceed": upper CI of MFSMC/PID mean RMS <= 1.25
DIVERGED_MAX = 0.10  # (f) a law must not diverge in more than 10% of its flights
PAPER_DELAY = 0.003  # s, paper 4.3: "a 3ms input delay"
PAPER_BIAS = 0.01  # rad/s, paper 4.3: gyro bias
PAPER_CF_TAU = 1.0  # s, paper 4.1: complementary filter time constant
PAPER_LAM = 1.0  # paper 4.3: "its current value of 1"
SMALL_DELAY = 0.003  # s, (e): "relatively minor" feedback delays: up to the paper's 3 ms
BOOTSTRAP = 2000
BOOTSTRAP_SEED = 0

ANGLES = ("phi", "theta", "psi")
DOFS = ("z", "phi", "theta", "psi")
SYMBOL = {"z": "z", "phi": "φ", "theta": "θ", "psi": "ψ"}
UNIT = {"z": "m", "phi": "rad", "theta": "rad", "psi": "rad"}
LETTER = {"stable": "S", "marginal": "M", "unstable": "U"}
MFSMC_LAWS = ("mfsmc_input", "mfsmc_state")

REPRODUCED, PARTLY, NOT_REPRODUCED, NOT_EVALUATED = (
    "reproduced", "partly reproduced", "not reproduced", "not evaluated",
)  # fmt: skip
MARKER = re.compile(r"^[ \t]*#[ \t]*paper-claim:[ \t]*(\S+)[ \t]*$", re.MULTILINE)


# --------------------------------------------------------------------------------------------
# Claims and roles


@dataclasses.dataclass(frozen=True)
class Claim:
    key: str
    letter: str
    title: str
    section: str
    quote: str
    reading: str  # how the claim is read into checks


CLAIMS: dict[str, Claim] = {c.key: c for c in (
    Claim(
        "pid_offset", "a", "PID attitude offset: the true angles settle to -τ·b",
        "4.3",
        "For the results of the PID controller (Fig. 1), the three Euler angles settle to "
        "-0.01 rad due to the bias of 0.01 rad that was added to the gyroscope model. State "
        "estimation results (Fig. 1) show that the estimated values for the Euler angles are "
        "driven to zero, which confirms that the controllers are acting as intended",
        "REFERENCE §4 and §6 read this as the complementary filter (Eq. 17, τ = 1 s) putting the "
        "estimate τ·b above the truth, so a controller that drives the estimate to zero leaves "
        "the true angle at -τ·b (-0.01 rad for b = 0.01 rad/s). Tested on a constant hover (no "
        "reference motion, so no tracking lag) over the gyro bias and the filter τ.",
    ),
    Claim(
        "mfsmc_pair", "b", "Input-based and state-based MFSMC perform alike",
        "4.3, 4.4",
        "Both quantitatively and qualitatively, the simulated performance of the input-based "
        "MFSMC algorithm (Fig. 2) and the state-based MFSMC algorithm (Fig. 1) are very similar "
        "[...] the input-based MFSMC algorithm and the state-based MFSMC algorithm have been "
        "shown to provide nearly identical performance in simulation",
        "The paper's metric is the RMS of the true tracking errors (4.4). Both laws fly the "
        "paper's conditions on the same noise; the per-flight differences are paired.",
    ),
    Claim(
        "mfsmc_offset", "c", "MFSMC steady-state angle errors, with and without gyro bias",
        "4.3",
        "Like the PID results, the three Euler angles settle to nonzero values for the MFSMC "
        "simulation results. [...] When the simulation was run with the gyroscope bias set to "
        "zero, steady-state error for the Euler angles was reduced but still present.",
        "The steady-state error is the true error at the end of a flight whose references have "
        "been constant for a long time (final_*). Both MFSMC laws, gyro bias 0.01 rad/s and 0.",
    ),
    Claim(
        "lambda", "d", "Sliding-surface slope λ: 1 works, 2 is marginal, larger is unstable",
        "4.3",
        "A possible solution is to make the controller more aggressive by increasing the "
        "parameter λ from its current value of 1. Further simulations showed that the system "
        "becomes marginally stable with unacceptable oscillations for a value of λ = 2 and "
        "completely unstable for larger values.",
        "Under the paper's conditions (3 ms delay, datasheet noise, 0.01 rad/s bias): λ = 1 "
        "mostly stable, λ = 2 mostly marginal (bounded, oscillating), every λ > 2 mostly "
        "unstable (diverged, growing or drifting), for each MFSMC law.",
    ),
    Claim(
        "hosm", "e", "Levant's HOSM loses stability with minor delays or estimation errors",
        "2.2",
        "Simulations of the MFSMC algorithm proposed by Levant [18] showed that instability "
        "occurs even for relatively minor feedback delays or state estimation errors, thus it "
        "was discounted as a candidate for implementation.",
        "Read causally, with 'loses stability' = the majority of flights marginal or unstable "
        "(a sustained oscillation counts; divergence is not required): (1) a delay of at most "
        "3 ms destabilises a configuration that is stable without delay; (2) the paper's "
        "estimator destabilises it at a delay (<= 3 ms) at which perfect feedback is stable; "
        "(3) under the paper's conditions it is not stable.",
    ),
    Claim(
        "pid_vs_mfsmc", "f", "MFSMC can approach or exceed PID (RMS tracking errors)",
        "4.4",
        "Simulations have indicated that with improved state estimation and guidance "
        "algorithms, the performance of a MFSMC flight controller can approach or exceed that "
        "of a PID-based flight controller without the tedious tuning process.",
        "Under the paper's conditions, the mean RMS true tracking error of each MFSMC law is at "
        "most 25% above PID's (upper 95% bound of the ratio) in every controlled DOF. The same "
        "section's HARDWARE observation (MFSMC better in altitude, PID better in roll and pitch) "
        "is shown for comparison but is not part of the verdict.",
    ),
)}  # fmt: skip


@dataclasses.dataclass(frozen=True)
class Role:
    """What one results folder is for, and what it must contain."""

    name: str  # claim[:variant]
    purpose: str
    controllers: tuple[str, ...] = ()  # every one of these must be in the sweep
    axes: tuple[str, ...] = ()  # every one of these must be a grid axis
    settings: tuple[tuple[str, Any], ...] = ()  # SimConfig fields that must have these values
    hover: bool | None = None  # True: constant-hover trajectory required; False: manoeuvres

    @property
    def claim(self) -> str:
        return self.name.split(":")[0]

    @property
    def dirname(self) -> str:
        return self.name.replace(":", "-")


_EST = (("feedback", "estimated"),)
ROLES: dict[str, Role] = {r.name: r for r in (
    Role("pid_offset", "PID on a hover, gyro bias x filter τ", ("pid",),
         ("sensors.gyro_bias_scale", "estimator.cf_tau"), _EST, hover=True),
    Role("pid_offset:drag", "PID on a hover, filter τ x drag coefficient", ("pid",),
         ("estimator.cf_tau", "plant.kt"), _EST, hover=True),
    Role("pid_offset:trajectory", "PID on the default trajectory, gyro bias", ("pid",),
         ("sensors.gyro_bias_scale",), _EST, hover=False),
    Role("mfsmc_pair", "both MFSMC laws, paper conditions, paired noise", MFSMC_LAWS, (), _EST),
    Role("mfsmc_offset", "both MFSMC laws, default trajectory, bias on/off", MFSMC_LAWS,
         ("sensors.gyro_bias_scale",), _EST, hover=False),
    Role("mfsmc_offset:hover", "both MFSMC laws, hover, bias on/off", MFSMC_LAWS,
         ("sensors.gyro_bias_scale",), _EST, hover=True),
    Role("lambda:delay", "λ x input delay", (), ("mfsmc.lam", "delay.input"), _EST),
    Role("lambda:noise", "λ x sensor noise", (), ("mfsmc.lam", "sensors.noise_scale"), _EST),
    Role("lambda:ideal", "λ x delay, no noise, no gyro bias", (), ("mfsmc.lam", "delay.input"), _EST),
    Role("lambda:true", "λ x delay, perfect state feedback", (), ("mfsmc.lam", "delay.input"),
         (("feedback", "true"),)),
    Role("hosm", "HOSM (r = 2), estimator, delay x noise", ("hosm",), ("delay.input",),
         _EST + (("hosm_order", 2),)),
    Role("hosm:true", "HOSM (r = 2), perfect feedback, delay", ("hosm",), ("delay.input",),
         (("feedback", "true"), ("hosm_order", 2))),
    Role("hosm:r3", "HOSM (r = 3), estimator, delay x noise", ("hosm",), ("delay.input",),
         _EST + (("hosm_order", 3),)),
    Role("hosm:r3-true", "HOSM (r = 3), perfect feedback, delay", ("hosm",), ("delay.input",),
         (("feedback", "true"), ("hosm_order", 3))),
    Role("pid_vs_mfsmc", "PID and both MFSMC laws, paper conditions", ("pid",), (), _EST),
)}  # fmt: skip


@dataclasses.dataclass
class Run:
    """One results folder, with the role it plays."""

    role: Role
    path: Path
    label: str  # the folder as given on the command line
    table: pd.DataFrame
    manifest: dict
    sweep: Any  # mfsmc_jax.sweep.Sweep
    found_by: str  # "marker" or "folder name"
    reclassified: int = 0  # flights whose stored status differs from the classification used
    growth_changes: pd.DataFrame | None = None  # flights whose class the growth rules changed

    def value(self, path: str) -> np.ndarray:
        """Per-row value of a parameter: its column if it is a sweep axis, else the base value."""
        if path in self.table.columns:
            return self.table[path].to_numpy(dtype=np.float64)
        from mfsmc_jax.params import get_path

        return np.full(len(self.table), float(get_path(self.sweep.params, path)))

    def law(self, name: str) -> pd.DataFrame:
        return self.table[self.table["controller"] == name]

    def laws(self) -> list[str]:
        return list(dict.fromkeys(self.table["controller"]))


def _is_hover(params) -> bool:
    tr = params.trajectory
    return all(not (d.steps or d.ramps or d.sines) for d in tr)


def identify(path: Path) -> tuple[Role, str]:
    """The role of a results folder: its ``# paper-claim:`` line, else its name."""
    toml = path / "sweep.toml"
    if toml.is_file():
        found = MARKER.findall(toml.read_text(encoding="utf-8"))
        if len(set(found)) > 1:
            raise ConfigError(f"{toml}: several '# paper-claim:' lines ({', '.join(found)})")
        if found:
            name = found[0]
            if name not in ROLES:
                raise ConfigError(f"{toml}: '# paper-claim: {name}': unknown role; allowed: "
                                  + ", ".join(ROLES))  # fmt: skip
            return ROLES[name], "marker"
    by_dir = {r.dirname: r for r in ROLES.values()}
    if path.name in by_dir:
        return by_dir[path.name], "folder name"
    raise ConfigError(
        f"{path}: cannot tell which claim this folder tests: no '# paper-claim: ROLE' line in "
        f"its sweep.toml and its name is not a role; allowed names: {', '.join(by_dir)}"
    )


def load_run(text: str | Path) -> Run:
    """Read, identify and check one results folder."""
    from mfsmc_jax import results
    from mfsmc_jax.stability import classify_causes
    from mfsmc_jax.sweep import sweep_from_manifest

    path = Path(text)
    if not (path / "results.parquet").is_file() or not (path / "manifest.json").is_file():
        raise ConfigError(f"{text}: no results.parquet and manifest.json there; allowed: a folder "
                          "written by `mfsmc-jax sweep --out DIR` (after the sweep has finished)")  # fmt: skip
    role, found_by = identify(path)
    manifest = results.load_manifest(path)
    sweep = sweep_from_manifest(manifest)
    table = results.load_results(path)
    problems = []
    laws = set(table["controller"])
    missing = [c for c in role.controllers if c not in laws]
    if missing:
        problems.append(f"controllers {', '.join(missing)} missing")
    if role.claim == "lambda" and not laws & set(MFSMC_LAWS):
        problems.append("no MFSMC controller")
    grid = {a.path for a in sweep.grid}
    missing = [a for a in role.axes if a not in grid]
    if missing:
        problems.append(f"grid axes {', '.join(missing)} missing")
    for key, want in role.settings:
        have = getattr(sweep.config, key)
        if have != want:
            problems.append(f"{key} = {have!r} (needs {want!r})")
    if role.hover is not None and _is_hover(sweep.params) != role.hover:
        problems.append("needs a constant-hover trajectory" if role.hover
                        else "needs a trajectory with manoeuvres, not a hover")  # fmt: skip
    if problems:
        raise ConfigError(f"{text}: found by its {found_by} to be '{role.name}' "
                          f"({role.purpose}), but: {'; '.join(problems)}")  # fmt: skip
    # The classes are derived from the metrics; recompute them with the sweep's thresholds (its
    # [sweep.classify], else the package defaults now), so that a change of the defaults after
    # the sweep ran cannot leave the report on stale classes.
    stored = table["status"].astype(str).to_numpy()
    table = table.copy()
    status, cause = classify_causes(table, sweep.classify)
    table["status"] = status.astype(str).to_numpy()
    table["cause"] = cause.astype(str).to_numpy()
    changed = int((stored != table["status"].to_numpy()).sum())
    return Run(role, path, str(text), table, manifest, sweep, found_by, changed,
               growth_changes(table, sweep.classify))  # fmt: skip


GROWTH_COLUMNS = ("growth_", "tail_std_", "t_limit_", "tail_frac_")


def growth_changes(table: pd.DataFrame, classify) -> pd.DataFrame:
    """Flights whose class differs between the oscillation-only rules (divergence, oscillation
    index: the classes before growth and drift were measured) and the current ones, counted by
    (controller, old class, new class, cause)."""
    from mfsmc_jax.stability import classify_causes

    legacy = table[[c for c in table.columns if not c.startswith(GROWTH_COLUMNS)]]
    old, _ = classify_causes(legacy, classify)
    diff = table[old.to_numpy() != table["status"].to_numpy()].assign(old=old)
    cols = ["controller", "old", "status", "cause"]
    if diff.empty:
        return pd.DataFrame(columns=cols + ["flights"])
    return diff.groupby(cols, sort=False).size().rename("flights").reset_index()


def load_runs(dirs: Iterable[str | Path]) -> dict[str, Run]:
    runs: dict[str, Run] = {}
    for d in dirs:
        run = load_run(d)
        if run.role.name in runs:
            raise ConfigError(f"{d}: role '{run.role.name}' given twice (also {runs[run.role.name].label})")
        runs[run.role.name] = run
    return runs


# --------------------------------------------------------------------------------------------
# Statistics


@dataclasses.dataclass(frozen=True)
class Est:
    mean: float
    half: float  # half-width of the 95% CI (nan for n < 2)
    n: int

    @property
    def lo(self) -> float:
        return self.mean - self.half

    @property
    def hi(self) -> float:
        return self.mean + self.half

    def excludes_zero(self) -> bool:
        return bool(np.isfinite(self.half) and abs(self.mean) > self.half)


def _t95(dof: float) -> float:
    from scipy import stats

    return float(stats.t.ppf(0.975, dof))


def mean_ci(x) -> Est:
    """Mean and the half-width of its 95% Student t interval."""
    x = np.asarray(x, dtype=np.float64)
    x = x[np.isfinite(x)]
    n = x.size
    if n == 0:
        return Est(math.nan, math.nan, 0)
    if n == 1:
        return Est(float(x[0]), math.nan, 1)
    return Est(float(x.mean()), _t95(n - 1) * float(x.std(ddof=1)) / math.sqrt(n), n)


def welch_ci(a, b) -> Est:
    """mean(a) - mean(b) with a 95% Welch interval."""
    a, b = (np.asarray(v, dtype=np.float64) for v in (a, b))
    a, b = a[np.isfinite(a)], b[np.isfinite(b)]
    if a.size < 2 or b.size < 2:
        d = a.mean() - b.mean() if a.size and b.size else math.nan
        return Est(float(d), math.nan, int(min(a.size, b.size)))
    va, vb = a.var(ddof=1) / a.size, b.var(ddof=1) / b.size
    se = math.sqrt(va + vb)
    if se == 0:
        return Est(float(a.mean() - b.mean()), 0.0, int(min(a.size, b.size)))
    dof = (va + vb) ** 2 / (va**2 / (a.size - 1) + vb**2 / (b.size - 1))
    return Est(float(a.mean() - b.mean()), _t95(dof) * se, int(min(a.size, b.size)))


def wilson(k: int, n: int) -> tuple[float, float]:
    """95% Wilson interval of a fraction k/n."""
    if n == 0:
        return (math.nan, math.nan)
    z = 1.959963984540054
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (max(0.0, centre - half), min(1.0, centre + half))


def ratio_ci(num, den) -> tuple[float, float, float]:
    """mean(num) / mean(den) and its 95% percentile bootstrap interval (paired rows)."""
    num, den = np.asarray(num, np.float64), np.asarray(den, np.float64)
    n = num.size
    if n == 0:
        return (math.nan, math.nan, math.nan)
    ratio = float(num.mean() / den.mean())
    if n == 1:
        return (ratio, math.nan, math.nan)
    rng = np.random.default_rng(BOOTSTRAP_SEED)
    idx = rng.integers(0, n, size=(BOOTSTRAP, n))
    r = num[idx].mean(axis=1) / den[idx].mean(axis=1)
    lo, hi = np.percentile(r, [2.5, 97.5])
    return (ratio, float(lo), float(hi))


# --------------------------------------------------------------------------------------------
# Markdown


def num(x: float, digits: int = 4) -> str:
    """A number with ``digits`` significant digits; NaN as n/a."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "n/a"
    if isinstance(x, (float, np.floating)) and math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return f"{float(x) + 0.0:.{digits}g}" if x != 0 else "0"


def half(e: Est) -> str:
    return num(e.half, 2)


def frac(k: int, n: int) -> str:
    lo, hi = wilson(k, n)
    return f"{k}/{n} [{num(lo, 2)}, {num(hi, 2)}]" if n else "0/0"


def md_table(header: Sequence[str], rows: Iterable[Sequence[Any]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def mark(ok: bool | None) -> str:
    return "n/a" if ok is None else ("yes" if ok else "no")


# --------------------------------------------------------------------------------------------
# Checks and claim sections


@dataclasses.dataclass
class Check:
    text: str
    passed: bool | None  # None: not evaluable (data missing)
    detail: str = ""


def verdict(checks: Sequence[Check]) -> str:
    """The verdict rule of the module docstring."""
    done = [c.passed for c in checks if c.passed is not None]
    if not done:
        return NOT_EVALUATED
    if all(done):
        return REPRODUCED
    return PARTLY if any(done) else NOT_REPRODUCED


@dataclasses.dataclass
class ClaimResult:
    claim: Claim
    checks: list[Check]
    body: list[str]  # Markdown blocks of the measurements
    explain: list[str]  # Markdown blocks: modelling choices and explanation tests
    runs: list[Run]
    key_numbers: str = ""  # one line for the summary table

    @property
    def verdict(self) -> str:
        return verdict(self.checks)


class Section:
    """Collects the Markdown of one claim; tables get a caption ``Table <id>: ...``."""

    def __init__(self) -> None:
        self.blocks: list[str] = []

    def text(self, s: str) -> None:
        self.blocks.append(s)

    def table(self, tid: str, caption: str, header, rows) -> None:
        self.blocks.append(f"Table {tid}: {caption}\n\n{md_table(header, rows)}")


def _sources(runs: Sequence[Run]) -> str:
    return ", ".join(f"`{r.label}` ({r.role.name})" for r in runs)


def _ok(t: pd.DataFrame) -> pd.DataFrame:
    return t[~t["diverged"].astype(bool)]


def _close(a, v) -> np.ndarray:
    return np.isclose(np.asarray(a, np.float64), v, rtol=1e-6, atol=1e-12)


def _missing(claim: Claim, role: str) -> ClaimResult:
    return ClaimResult(claim, [], [f"No results for the main sweep (role `{role}`): not evaluated."], [], [])


# ---- (a) PID offset ------------------------------------------------------------------------


def _pid_offset_groups(run: Run) -> list[dict]:
    """PID flights grouped by (bias scale, cf_tau, kt): offsets against -cf_tau * b per axis."""
    t = run.law("pid")
    pos = run.table.index.get_indexer(t.index)
    scale = run.value("sensors.gyro_bias_scale")[pos]
    bias = {a: run.value(f"sensors.gyro_bias_{a}")[pos] * scale for a in ANGLES}
    tau, kt = run.value("estimator.cf_tau")[pos], run.value("plant.kt")[pos]
    groups = []
    for (sv, tv, kv), g in t.groupby([scale, tau, kt], sort=True):
        sel = (scale == sv) & (tau == tv) & (kt == kv)
        ok = _ok(g)
        row = {"scale": float(sv), "tau": float(tv), "kt": float(kv), "n": len(g), "n_ok": len(ok),
               "status": majority(g["status"]), "counts": status_counts(g["status"])}  # fmt: skip
        for a in ANGLES:
            b = float(bias[a][sel][0])
            row[f"b_{a}"] = b
            row[f"pred_{a}"] = -float(tv) * b
            row[f"fin_{a}"] = mean_ci(ok[f"final_{a}"])
            row[f"est_{a}"] = mean_ci(ok[f"rms_est_{a}"])
            row[f"rms_{a}"] = mean_ci(ok[f"rms_{a}"])
        row["match"] = row["status"] == "stable" and all(
            _offset_ok(row[f"fin_{a}"].mean, row[f"pred_{a}"]) for a in ANGLES)  # fmt: skip
        groups.append(row)
    return groups


def _offset_ok(mean: float, pred: float) -> bool:
    return bool(np.isfinite(mean) and abs(mean - pred) <= max(OFFSET_REL_TOL * abs(pred), OFFSET_ABS_TOL))


def _at_paper_point(g: dict) -> bool:
    return all(math.isclose(g[f"b_{a}"], PAPER_BIAS, rel_tol=1e-6) for a in ANGLES) and math.isclose(
        g["tau"], PAPER_CF_TAU, rel_tol=1e-6
    )


def claim_pid_offset(runs: dict[str, Run]) -> ClaimResult:
    claim = CLAIMS["pid_offset"]
    run = runs.get("pid_offset")
    if run is None:
        return _missing(claim, "pid_offset")
    s, x = Section(), Section()
    groups = _pid_offset_groups(run)
    m = run.sweep.params.metrics
    window = f"[{num(float(m.eval_start))}, {num(run.sweep.config.duration)}] s"
    s.text(f"Data: {_sources([run])}; PID, constant hover, {num(run.sweep.config.duration)} s "
           f"flights; final = true angle error at the end of the flight; estimated-error RMS over "
           f"the evaluation window {window}. Predicted = -cf_tau·b per axis.")  # fmt: skip
    rows = []
    for g in groups:
        cells = [num(g["scale"]), num(g["b_phi"]), num(g["tau"]), num(g["pred_phi"])]
        for a in ANGLES:
            cells += [num(g[f"fin_{a}"].mean), half(g[f"fin_{a}"])]
        est = max(g[f"est_{a}"].mean for a in ANGLES)
        match = all(_offset_ok(g[f"fin_{a}"].mean, g[f"pred_{a}"]) for a in ANGLES)
        cells += [num(est), f"{g['counts']['stable']}/{g['n']}", mark(match)]
        rows.append(cells)
    s.table("a1", "PID final true angle errors on a hover against the prediction -cf_tau·b "
            f"(mean and 95% CI half-width over seeds; 'matches': every angle within "
            f"max({OFFSET_REL_TOL:.0%}, {OFFSET_ABS_TOL * 1e3:g} mrad) of the prediction)",
            ["bias scale", "b [rad/s]", "cf_tau [s]", "predicted [rad]", "final φ", "±", "final θ",
             "±", "final ψ", "±", "est. RMS max(φ,θ,ψ) [rad]", "stable", "matches"], rows)  # fmt: skip

    checks = []
    paper = [g for g in groups if _at_paper_point(g)]
    if paper:
        g = paper[0]
        settled = g["status"] == "stable"
        for a in ANGLES:
            e = g[f"fin_{a}"]
            checks.append(Check(
                f"{SYMBOL[a]} settles to {num(g[f'pred_{a}'])} rad (b = {num(PAPER_BIAS)} rad/s, τ = "
                f"{num(PAPER_CF_TAU)} s): measured {num(e.mean)} ± {half(e)} rad, majority {g['status']}",
                settled and _offset_ok(e.mean, g[f"pred_{a}"]),
            ))  # fmt: skip
        worst = max(g[f"est_{a}"].mean for a in ANGLES)
        limit = OFFSET_REL_TOL * abs(g["pred_phi"])
        checks.append(Check(
            f"the estimated angles are driven to zero: largest estimated-error RMS over {window} is "
            f"{num(worst)} rad (<= {OFFSET_REL_TOL:.0%} of |τ·b| = {num(limit)} rad)",
            bool(worst <= limit),
        ))  # fmt: skip
    else:
        checks.append(Check("the paper's point (b = 0.01 rad/s, τ = 1 s) is in the grid", None))
    taus = {g["tau"] for g in groups if g["scale"] != 0}
    bad = [g for g in groups if not (g["status"] == "stable" and all(
        _offset_ok(g[f"fin_{a}"].mean, g[f"pred_{a}"]) for a in ANGLES))]  # fmt: skip
    unsettled = [g for g in groups if g["status"] != "stable"]
    if len(taus) >= 2:
        checks.append(Check(
            f"the angles settle to -τ·b over the whole grid (bias scale x τ, {len(taus)} values of τ "
            f"with b ≠ 0): {len(groups) - len(bad)} of {len(groups)} grid points settle (majority "
            f"stable) and match in all three angles"
            + (" (not: " + ", ".join(f"bias scale {num(g['scale'])} / τ {num(g['tau'])}" for g in bad) + ")"
               if bad else ""),
            not bad,
        ))  # fmt: skip
    else:
        checks.append(Check("the angles settle to -τ·b over the grid (needs 2 or more values of τ "
                            "with b ≠ 0)", None))  # fmt: skip
    if unsettled:
        pts = ", ".join(f"bias scale {num(g['scale'])} / τ {num(g['tau'])}: {g['status']}" for g in unsettled)
        s.text(f"Grid points that did not settle (majority not stable): {pts}. Their final errors "
               f"are snapshots of an oscillation, not offsets.")  # fmt: skip

    # explanation: the default trajectory
    tr = runs.get("pid_offset:trajectory")
    if tr is not None:
        t = tr.law("pid")
        scale = tr.value("sensors.gyro_bias_scale")[tr.table.index.get_indexer(t.index)]
        tau0 = float(tr.value("estimator.cf_tau")[0])
        rows, by = [], {}
        for sc in sorted(set(scale)):
            g = _ok(t[scale == sc])
            by[sc] = g
            rows.append([num(sc), num(-tau0 * sc * float(tr.value("sensors.gyro_bias_phi")[0]))]
                        + sum(([num(mean_ci(g[f"final_{a}"]).mean), half(mean_ci(g[f"final_{a}"]))] for a in ANGLES), [])
                        + [f"{len(g)}/{int((scale == sc).sum())}"])  # fmt: skip
        x.table("a2", f"Explanation test: the same PID on the default trajectory "
                f"({num(tr.sweep.config.duration)} s flights, final = true error at the end)",
                ["bias scale", "predicted [rad]", "final φ", "±", "final θ", "±", "final ψ", "±",
                 "not diverged"], rows)  # fmt: skip
        if 0.0 in by and 1.0 in by:
            effect = {a: welch_ci(by[1.0][f"final_{a}"], by[0.0][f"final_{a}"]) for a in ANGLES}
            pred = -tau0 * float(tr.value("sensors.gyro_bias_phi")[0])
            zero = {a: mean_ci(by[0.0][f"final_{a}"]).mean for a in ANGLES}
            lag = max(abs(v) for v in zero.values())
            x.text(
                "On the trajectory, the final errors without any bias are already "
                + ", ".join(f"{SYMBOL[a]} {num(zero[a])}" for a in ANGLES)
                + f" rad (largest {num(lag)} rad, {num(lag / abs(pred), 2)} times the predicted "
                f"offset)" + (": tracking error of the slow PID left from the manoeuvres" if lag > abs(pred) else "")
                + ". The part due "
                "to the bias (bias scale 1 minus 0, Welch 95% CI) is "
                + ", ".join(f"{SYMBOL[a]} {num(effect[a].mean)} ± {half(effect[a])}" for a in ANGLES)
                + f" rad against the predicted {num(pred)} rad: "
                + ", ".join(f"{SYMBOL[a]} {'matches' if _offset_ok(effect[a].mean, pred) else 'does not match'}"
                            for a in ANGLES)
                + (". So a flight of this length on this trajectory does not show the offset; the "
                   "hover flights of Table a1 do." if not all(_offset_ok(effect[a].mean, pred) for a in ANGLES)
                   else ". The bias effect shows even on the trajectory.")
            )  # fmt: skip
    if unsettled or bad:
        x.text("Modelling choice behind the points that do not settle: the roll and pitch "
               "estimates come from the accelerometer, whose angles lag the true tilt by the "
               "translational-drag dynamics (plant.kt, time constant m/kt; REFERENCE §1 chose "
               "kt = 0.25 kg/s, the paper gives no drag); with a short filter τ the complementary "
               "filter trusts that lagging signal more, and the slow PID loop through it rings or "
               "grows. Yaw (magnetometer) has no such loop.")  # fmt: skip
    dr = runs.get("pid_offset:drag")
    if dr is not None:
        dg = _pid_offset_groups(dr)
        rows = [[num(g["tau"]), num(g["kt"]), num(g["pred_phi"])]
                + sum(([num(g[f"fin_{a}"].mean), half(g[f"fin_{a}"])] for a in ANGLES), [])
                + [g["status"], mark(g["match"])] for g in dg]  # fmt: skip
        x.table("a3", f"Explanation test of that: the hover flights against the drag coefficient "
                f"({_sources([dr])}, bias scale {num(dg[0]['scale'])})",
                ["cf_tau [s]", "kt [kg/s]", "predicted [rad]", "final φ", "±", "final θ", "±",
                 "final ψ", "±", "majority", "matches"], rows)  # fmt: skip
        parts, upward, mixed = [], True, False
        for tv in sorted({g["tau"] for g in dg}):
            ks = sorted((g for g in dg if g["tau"] == tv), key=lambda g: g["kt"])
            flags = [g["match"] for g in ks]
            upward &= flags == sorted(flags)  # no match below a non-match: an upper set of kt
            mixed |= any(flags) and not all(flags)
            good = [num(g["kt"]) for g in ks if g["match"]]
            parts.append(f"τ = {num(tv)} s settles to -τ·b at kt = {', '.join(good) or 'none'} of "
                         f"{', '.join(num(g['kt']) for g in ks)} kg/s")  # fmt: skip
        x.text("Result: " + "; ".join(parts) + ". " + (
            "The explanation holds: at every τ the offset appears exactly from some drag "
            "coefficient on, so whether -τ·b is reached depends on the drag/accelerometer loop."
            if upward and mixed else
            "The explanation is not confirmed by this sweep: the settling does not follow the drag "
            "coefficient monotonically."))  # fmt: skip
    elif bad:
        x.text("Explanation test not run (role `pid_offset:drag`).")
    paper_g = paper[0] if paper else None
    key = ("hover, b = 0.01, τ = 1: final φ/θ/ψ = "
           + "/".join(num(paper_g[f'fin_{a}'].mean, 3) for a in ANGLES) + " rad vs -0.01") if paper_g else ""
    return ClaimResult(claim, checks, s.blocks, x.blocks, [r for r in (run, tr) if r], key)


# ---- (b) MFSMC input vs state ----------------------------------------------------------------


def pair_table(run: Run, a: str, b: str) -> pd.DataFrame:
    """Flights of laws a and b side by side, by flight id (suffixes _a, _b)."""
    return run.law(a).merge(run.law(b), on="flight", suffixes=("_a", "_b"))


def claim_mfsmc_pair(runs: dict[str, Run]) -> ClaimResult:
    claim = CLAIMS["mfsmc_pair"]
    run = runs.get("mfsmc_pair")
    if run is None:
        return _missing(claim, "mfsmc_pair")
    s, x = Section(), Section()
    pairs = pair_table(run, "mfsmc_input", "mfsmc_state")
    both = pairs[~pairs["diverged_a"].astype(bool) & ~pairs["diverged_b"].astype(bool)]
    s.text(f"Data: {_sources([run])}; {len(pairs)} flight ids flown by both laws on the same noise; "
           f"{len(both)} pairs in which neither diverged enter the differences. Relative difference "
           f"= mean(input - state) / mean of both laws' values.")  # fmt: skip
    rows, checks = [], []
    for metric in [f"rms_{d}" for d in DOFS] + [f"final_{a}" for a in ANGLES]:
        va, vb = both[f"{metric}_a"].to_numpy(), both[f"{metric}_b"].to_numpy()
        d = mean_ci(va - vb)
        scale = float(np.mean(np.abs(va) + np.abs(vb)) / 2) if len(va) else math.nan
        rel, rel_h = d.mean / scale, d.half / scale
        ok = bool(abs(rel) + rel_h <= SIMILAR_REL) if metric.startswith("rms") and np.isfinite(rel_h) else None
        rows.append([metric, num(mean_ci(va).mean), num(mean_ci(vb).mean), num(d.mean), half(d),
                     num(100 * rel, 3), num(100 * rel_h, 2), mark(ok) if metric.startswith("rms") else "(info)"])  # fmt: skip
        if metric.startswith("rms"):
            dof = metric[4:]
            checks.append(Check(
                f"RMS {SYMBOL[dof]}: paired relative difference {num(100 * rel, 3)}% ± "
                f"{num(100 * rel_h, 2)}% lies within ±{SIMILAR_REL:.0%}", ok))  # fmt: skip
    s.table("b1", "input-based minus state-based MFSMC, paired by flight id (mean and 95% CI "
            f"half-width; 'similar': the whole CI of the relative difference within ±{SIMILAR_REL:.0%})",
            ["metric", "input mean", "state mean", "difference", "±", "relative [%]", "± [%]",
             "similar"], rows)  # fmt: skip
    same = int((pairs["status_a"] == pairs["status_b"]).sum())
    ca, cb = status_counts(pairs["status_a"]), status_counts(pairs["status_b"])
    s.table("b2", "stability classes of the two laws on the same flights",
            ["law", "stable", "marginal", "unstable"],
            [["mfsmc_input"] + [ca[k] for k in SEVERITY], ["mfsmc_state"] + [cb[k] for k in SEVERITY]])  # fmt: skip
    checks.append(Check(f"the two laws put a flight in the same stability class in {frac(same, len(pairs))} "
                        f"of the pairs (>= {AGREE_MIN:.0%})", bool(same >= AGREE_MIN * len(pairs)) if len(pairs) else None))  # fmt: skip
    rels = [abs(float(r[5])) for r in rows[:4] if r[5] != "n/a"]
    key = f"largest paired RMS difference {num(max(rels), 2)}%; same class in {same}/{len(pairs)}" if rels else ""
    x.text("Why the two are so close here: with u(k-1) and u(k-2) taken from the controllers' "
           "actuator model (the paper's 4.2), the state-based law reduces to "
           "u = û - b̂⁻¹(S' + (K - φ')·sat) and the input-based one adds only the extrapolation "
           "û(t_k) - û(t_k-1), one 2.5 ms step of a 0.3 s lag (mfsmc_jax/controllers/mfsmc.py). "
           "The agreement is therefore largely structural in this reading of Eqs. 6-14.")  # fmt: skip
    if verdict(checks) != REPRODUCED:
        x.text("Modelling choices that separate the two laws: the input-based law's "
               "2u(k-1) - u(k-2) extrapolation of the estimated applied input (actuator model "
               "τ̂ = 0.3 s against the plant's 0.25 s), against the state-based law's f̂ from the "
               "estimated accelerations; and the boundary-layer form (SimConfig.boundary_layer).")  # fmt: skip
    return ClaimResult(claim, checks, s.blocks, x.blocks, [run], key)


# ---- (c) MFSMC steady-state errors ---------------------------------------------------------


def _offset_rows(run: Run) -> dict[tuple[str, str], tuple[Est, Est]]:
    """(law, angle) -> (with the paper's bias, without bias) final-error estimates."""
    scale = run.value("sensors.gyro_bias_scale")
    base = run.value("sensors.gyro_bias_phi")
    out = {}
    for law in MFSMC_LAWS:
        t = run.law(law)
        p = run.table.index.get_indexer(t.index)
        on = _ok(t[_close(scale[p] * base[p], PAPER_BIAS)])
        off = _ok(t[_close(scale[p], 0.0)])
        for a in ANGLES:
            out[(law, a)] = (mean_ci(on[f"final_{a}"]), mean_ci(off[f"final_{a}"]))
    return out


def present(e: Est) -> bool:
    return bool(np.isfinite(e.mean) and abs(e.mean) >= PRESENT_MIN and e.excludes_zero())


def _offset_table(sec: Section, tid: str, caption: str, rows: dict) -> None:
    out = []
    for (law, a), (on, off) in rows.items():
        out.append([law, SYMBOL[a], num(on.mean), half(on), num(off.mean), half(off), mark(present(on)),
                    mark(present(off)), mark(abs(off.mean) < abs(on.mean))])  # fmt: skip
    sec.table(tid, caption, ["law", "angle", "with bias [rad]", "±", "without bias [rad]", "±",
                             "present with", "present without", "reduced"], out)  # fmt: skip


def claim_mfsmc_offset(runs: dict[str, Run]) -> ClaimResult:
    claim = CLAIMS["mfsmc_offset"]
    run = runs.get("mfsmc_offset")
    if run is None:
        return _missing(claim, "mfsmc_offset")
    s, x = Section(), Section()
    rows = _offset_rows(run)
    last = _last_reference_change(run.sweep.params)
    s.text(f"Data: {_sources([run])}; default trajectory, {num(run.sweep.config.duration)} s flights "
           f"(references constant from {num(last)} s on); final = true angle error at the end. "
           f"'Present': |mean| >= {PRESENT_MIN * 1e3:g} mrad and the 95% CI excludes 0; "
           f"'reduced': |mean without bias| < |mean with bias|.")  # fmt: skip
    _offset_table(s, "c1", "MFSMC final true angle errors with the paper's gyro bias (0.01 rad/s) "
                  "and without (mean and 95% CI half-width over seeds)", rows)  # fmt: skip
    n = len(rows)
    on = [k for k, (a, _) in rows.items() if present(a)]
    red = [k for k, (a, b) in rows.items() if abs(b.mean) < abs(a.mean)]
    off = [k for k, (_, b) in rows.items() if present(b)]
    checks = [
        Check(f"with bias, the angles settle to non-zero values: present in {len(on)} of {n} (law, angle)", len(on) == n),
        Check(f"without bias the error is reduced: in {len(red)} of {n}", len(red) == n),
        Check(f"without bias the error is still present: in {len(off)} of {n}", len(off) == n),
    ]  # fmt: skip
    hv = runs.get("mfsmc_offset:hover")
    if hv is not None:
        hrows = _offset_rows(hv)
        _offset_table(x, "c2", f"Explanation test: the same on a constant hover "
                      f"({num(hv.sweep.config.duration)} s; {_sources([hv])})", hrows)  # fmt: skip
        h_off = [k for k, (_, b) in hrows.items() if present(b)]
        ks = {k: a.mean / PAPER_BIAS for k, (a, _) in hrows.items()}
        x.text(
            f"On the hover the error without bias is present in {len(h_off)} of {len(hrows)} (law, "
            f"angle); with bias the hover offsets are {num(min(ks.values()), 3)} to "
            f"{num(max(ks.values()), 3)} times b [s] (PID: -τ = -{num(PAPER_CF_TAU)} s). "
            + ("So the residual error without bias on the trajectory is left over from the "
               "manoeuvres (the accelerometer-based roll and pitch estimates are wrong while the "
               "vehicle drifts sideways after a tilt, and λ = 1 settles slowly), not an offset "
               "of the law itself. The paper's trajectory, its length and its estimator are not "
               "published, so whether its residual was of this kind cannot be told."
               if not h_off else
               "So the law keeps an error without bias even on a hover.")
        )  # fmt: skip
    else:
        x.text("Explanation test not run (role `mfsmc_offset:hover`).")
    key = (f"with bias {len(on)}/{n} present, without bias {len(off)}/{n} present, reduced {len(red)}/{n}")
    return ClaimResult(claim, checks, s.blocks, x.blocks, [r for r in (run, hv) if r], key)


def _last_reference_change(params) -> float:
    t = 0.0
    for d in params.trajectory:
        for c in d.steps:
            t = max(t, float(c.t0) + float(c.duration))
        for c in d.ramps:
            t = max(t, float(c.t1) + float(c.blend))
        for c in d.sines:
            t = max(t, float(c.t1))
    return t


# ---- (d) lambda ------------------------------------------------------------------------------


def _paper_rows(run: Run) -> np.ndarray:
    return (_close(run.value("delay.input"), PAPER_DELAY) & _close(run.value("sensors.noise_scale"), 1.0)
            & _close(run.value("sensors.gyro_bias_scale") * run.value("sensors.gyro_bias_phi"), PAPER_BIAS))  # fmt: skip


def claim_lambda(runs: dict[str, Run]) -> ClaimResult:
    claim = CLAIMS["lambda"]
    mains = [runs[r] for r in ("lambda:delay", "lambda:noise") if r in runs]
    if not mains:
        return _missing(claim, "lambda:delay or lambda:noise")
    s, x = Section(), Section()
    pooled = pd.concat([r.table[_paper_rows(r)] for r in mains], ignore_index=True)
    laws = [l for l in MFSMC_LAWS if l in set(pooled["controller"])]
    s.text(f"Data: {_sources(mains)}; the flights at the paper's conditions (delay "
           f"{num(PAPER_DELAY * 1e3)} ms, noise scale 1, gyro bias 0.01 rad/s), pooled: "
           f"{len(pooled)} flights. Fractions with 95% Wilson intervals; the majority class decides "
           f"(ties go to the worse class).")  # fmt: skip
    rows, checks, maj = [], [], {}
    for law in laws:
        t = pooled[pooled["controller"] == law]
        for lam, g in t.groupby("mfsmc.lam", sort=True):
            c = status_counts(g["status"])
            n = len(g)
            maj[(law, float(lam))] = majority(g["status"])
            tf = g.loc[g["diverged"].astype(bool), "t_fail"]
            rows.append([law, num(lam), n, frac(c["stable"], n), frac(c["marginal"], n), frac(c["unstable"], n),
                         maj[(law, float(lam))], num(float(tf.median())) if len(tf) else "-"])  # fmt: skip
    s.table("d1", "stability classes against λ at the paper's conditions",
            ["law", "λ", "flights", "stable", "marginal", "unstable", "majority", "median t_fail [s]"], rows)  # fmt: skip
    for law in laws:
        lams = sorted(l for (w, l) in maj if w == law)
        m1 = maj.get((law, PAPER_LAM))
        m2 = maj.get((law, 2.0))
        big = [l for l in lams if l > 2.0]
        checks.append(Check(f"{law}: λ = 1 works (majority stable): {m1 or 'not in grid'}",
                            None if m1 is None else m1 == "stable"))  # fmt: skip
        checks.append(Check(f"{law}: λ = 2 is marginally stable (majority marginal): {m2 or 'not in grid'}",
                            None if m2 is None else m2 == "marginal"))  # fmt: skip
        bad = [l for l in big if maj[(law, l)] != "unstable"]
        checks.append(Check(
            f"{law}: every λ > 2 is unstable (majority unstable): {len(big) - len(bad)} of {len(big)}"
            + (f" (not: λ = {', '.join(num(l) for l in bad)})" if bad else ""),
            None if not big else not bad,
        ))  # fmt: skip

    # the map over conditions, main and explanation sweeps
    map_rows, firsts, pattern = [], {}, {}
    lam_all: list[float] = sorted({float(v) for r in runs.values() if r.role.claim == "lambda"
                                   for v in r.table["mfsmc.lam"]})  # fmt: skip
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
                g = t[vals[p] == v]
                cls = {float(l): majority(gg["status"]) for l, gg in g.groupby("mfsmc.lam")}
                ns = [l for l in sorted(cls) if cls[l] != "stable"]
                un = [l for l in sorted(cls) if cls[l] == "unstable"]
                firsts[(role, law, float(v))] = (ns[0] if ns else None, un[0] if un else None)
                cond = f"delay {num(v * 1e3)} ms" if axis == "delay.input" else f"noise x{num(v)}"
                big = [l for l in cls if l > 2.0]
                pat = (cls.get(PAPER_LAM) == "stable" and cls.get(2.0) == "marginal" and bool(big)
                       and all(cls[l] == "unstable" for l in big))  # fmt: skip
                pattern[(role, law, cond)] = pat
                map_rows.append([role, law, cond] + [LETTER.get(cls.get(l, ""), "") for l in lam_all]
                                + [num(ns[0]) if ns else "-", num(un[0]) if un else "-", mark(pat)])  # fmt: skip
    s.table("d2", "majority class per λ (S stable, M marginal, U unstable) in every condition swept; "
            "lambda:ideal = no noise and no gyro bias (estimator kept), lambda:true = perfect state feedback",
            ["sweep", "law", "condition"] + [f"λ={num(l)}" for l in lam_all]
            + ["first λ not stable", "first λ unstable", "paper's pattern"], map_rows)  # fmt: skip
    holds = [f"{ro} {law} {cond}" for (ro, law, cond), p in pattern.items() if p]
    s.text("The paper's pattern (λ = 1 stable, λ = 2 marginal, every larger λ unstable) holds in: "
           + (", ".join(holds) if holds else "none of the conditions swept") + ".")  # fmt: skip
    for role, axis_name in (("lambda:delay", "delay"), ("lambda:noise", "noise scale")):
        per = {}
        for (ro, law, v), (_, b) in firsts.items():
            if ro == role:
                per.setdefault(law, []).append(f"{num(v * 1e3) + ' ms' if role == 'lambda:delay' else 'x' + num(v)}: "
                                               f"{num(b) if b else 'none'}")  # fmt: skip
        if per:
            s.text(f"First unstable λ against the {axis_name}: "
                   + "; ".join(f"{law} " + ", ".join(v) for law, v in per.items()) + ".")  # fmt: skip

    if verdict(checks) != REPRODUCED:
        x.text("Where the boundary sits depends on modelling choices the paper does not fix: the "
               "estimator (complementary-filter and low-pass lags, the sliding-mode differentiator "
               "on the sonar altitude and its Lipschitz bound), the actuator model mismatch "
               "(τ̂ = 0.3 s against 0.25 s), the input-gain bounds (model.uncertainty), the "
               "discretisation at 400 Hz, and what counts as 'marginal' (the oscillation index "
               "thresholds of [sweep.classify]). Evidence from the explanation sweeps:")  # fmt: skip
        lines = []
        for role, what in (("lambda:ideal", "ideal sensors (no noise, no bias)"),
                           ("lambda:true", "perfect state feedback")):  # fmt: skip
            r = runs.get(role)
            if r is None:
                lines.append(f"- {what}: not run (role `{role}`).")
                continue
            div = int(r.table["diverged"].astype(bool).sum())
            fs = [f"{law} at delay {num(v * 1e3)} ms: first λ not stable {num(a) if a else 'none'}, "
                  f"first unstable {num(b) if b else 'none'}"
                  for (ro, law, v), (a, b) in firsts.items() if ro == role]  # fmt: skip
            lines.append(f"- {what} (`{r.label}`): {div} of {len(r.table)} flights diverged; " + "; ".join(fs) + ".")
        x.text("\n".join(lines))
        spans = {}
        for role in ("lambda:delay", "lambda:noise"):
            for (ro, law, v), (_, b) in firsts.items():
                if ro == role:
                    spans.setdefault((role, law), []).append(b if b is not None else math.inf)
        step = min(np.diff(lam_all)) if len(lam_all) > 1 else math.nan
        wide = lambda role: [law for (ro, law), v in spans.items()  # noqa: E731
                             if ro == role and max(v) - min(v) > step * 1.01]  # fmt: skip
        if spans:
            d_wide, n_wide = wide("lambda:delay"), wide("lambda:noise")
            x.text(f"Across the delays swept the first unstable λ moves by more than one grid step "
                   f"for {', '.join(d_wide) or 'no law'}; across the noise scales for "
                   f"{', '.join(n_wide) or 'no law'}"
                   + (" — the sensor noise, not the delay, sets the boundary." if n_wide and not d_wide else "."))  # fmt: skip
        tr = runs.get("lambda:true")
        if tr is not None:
            div = int(tr.table["diverged"].astype(bool).sum())
            x.text("Reading: " + (
                "with perfect state feedback no flight diverges at any λ, so the divergence at "
                "λ >= 2 comes from the estimated feedback, not from the law, the delay or the "
                "discretisation alone."
                if div == 0 else
                f"{div} flights diverge even with perfect state feedback, so the law itself (with "
                "the delay and the discretisation) loses stability there."))  # fmt: skip
    key = "; ".join(f"{law}: λ=1 {maj.get((law, 1.0), '-')}, λ=2 {maj.get((law, 2.0), '-')}" for law in laws)
    return ClaimResult(claim, checks, s.blocks, x.blocks, mains + [runs[r] for r in ("lambda:ideal", "lambda:true") if r in runs], key)


# ---- (e) HOSM --------------------------------------------------------------------------------


def _hosm_groups(run: Run) -> list[dict]:
    t = run.law("hosm")
    p = run.table.index.get_indexer(t.index)
    d, nz = run.value("delay.input")[p], run.value("sensors.noise_scale")[p]
    out = []
    for (dv, nv), g in t.groupby([d, nz], sort=True):
        ok = _ok(g)
        out.append({"delay": float(dv), "noise": float(nv), "n": len(g), "counts": status_counts(g["status"]),
                    "status": majority(g["status"]), "rms_z": float(ok["rms_z"].median()) if len(ok) else math.nan,
                    "rms_phi": float(ok["rms_phi"].median()) if len(ok) else math.nan,
                    "osc_phi": float(ok["osc_phi"].median()) if len(ok) else math.nan})  # fmt: skip
    return out


def hosm_checks(est: Run | None, true: Run | None, label: str) -> list[Check]:
    """The three checks of claim (e) on one pair of sweeps (estimator, perfect feedback)."""
    tg = _hosm_groups(true) if true is not None else []
    eg = _hosm_groups(est) if est is not None else []
    small = lambda d: 0.0 < d <= SMALL_DELAY + 1e-12  # noqa: E731
    cls = lambda g: f"{g['status']} ({g['counts'][g['status']]}/{g['n']})"  # noqa: E731

    # (1) a minor delay destabilises a configuration that is stable without delay
    configs = [("perfect feedback", tg)] + [
        (f"estimator, noise x{num(n)}", [g for g in eg if g["noise"] == n])
        for n in sorted({g["noise"] for g in eg})
    ]  # fmt: skip
    parts, hits, evaluable = [], 0, False
    for name, gs in configs:
        base = [g for g in gs if g["delay"] == 0.0]
        near = sorted((g for g in gs if small(g["delay"])), key=lambda g: g["delay"])
        if not base or not near:
            continue
        evaluable = True
        lost = [g for g in near if g["status"] != "stable"]
        if base[0]["status"] != "stable":
            parts.append(f"{name}: already {cls(base[0])} at 0 ms")
        elif lost:
            hits += 1
            parts.append(f"{name}: {cls(base[0])} at 0 ms, {cls(lost[0])} at {num(lost[0]['delay'] * 1e3)} ms")
        else:
            parts.append(f"{name}: stable up to {num(near[-1]['delay'] * 1e3)} ms")
    checks = [Check(f"{label}: a minor delay (<= {num(SMALL_DELAY * 1e3)} ms) destabilises a "
                    f"configuration that is stable without delay: " + ("; ".join(parts) or "no data"),
                    bool(hits) if evaluable else None)]  # fmt: skip

    # (2) the estimator destabilises it at a minor delay where perfect feedback is stable
    parts, hits, evaluable = [], 0, False
    for d in sorted({g["delay"] for g in tg if g["delay"] <= SMALL_DELAY + 1e-12}):
        t = [g for g in tg if g["delay"] == d][0]
        e = [g for g in eg if g["delay"] == d]
        if not e:
            continue
        evaluable = True
        worse = [g for g in e if g["status"] != "stable"]
        if t["status"] == "stable" and worse:
            hits += 1
            parts.append(f"{num(d * 1e3)} ms: perfect feedback {cls(t)}, estimator {cls(worse[0])}")
    if evaluable and not hits:
        ts = sorted({g["status"] for g in tg if g["delay"] <= SMALL_DELAY + 1e-12})
        es = sorted({g["status"] for g in eg if g["delay"] <= SMALL_DELAY + 1e-12})
        parts.append(f"at no delay <= {num(SMALL_DELAY * 1e3)} ms (perfect feedback: {', '.join(ts)}; "
                     f"estimator: {', '.join(es)})")  # fmt: skip
    checks.append(Check(f"{label}: state estimation errors destabilise it where perfect feedback "
                        f"is stable: " + ("; ".join(parts) or "no data"), bool(hits) if evaluable else None))  # fmt: skip

    # (3) under the paper's conditions it is not stable
    paper = [g for g in eg if math.isclose(g["delay"], PAPER_DELAY, rel_tol=1e-6) and g["noise"] == 1.0]
    checks.append(Check(
        f"{label}: under the paper's conditions (estimator, {num(PAPER_DELAY * 1e3)} ms, datasheet "
        f"noise) it is not stable: " + (f"majority {cls(paper[0])}" if paper else "not in grid"),
        paper[0]["status"] != "stable" if paper else None,
    ))  # fmt: skip
    return checks


def claim_hosm(runs: dict[str, Run]) -> ClaimResult:
    claim = CLAIMS["hosm"]
    est, true = runs.get("hosm"), runs.get("hosm:true")
    if est is None and true is None:
        return _missing(claim, "hosm")
    s, x = Section(), Section()
    used = [r for r in (est, true) if r]
    s.text(f"Data: {_sources(used)}; Levant's quasi-continuous law with the package's gains and "
           f"the relative degree it assumes by default (hosm_order = 2). 'Not stable' = marginal or "
           f"unstable.")  # fmt: skip

    def rows_of(rs):
        rows = []
        for r in rs:
            fb = r.sweep.config.feedback
            for g in _hosm_groups(r):
                c = g["counts"]
                rows.append([r.role.name, f"r={r.sweep.config.hosm_order}, {fb}", num(g["delay"] * 1e3),
                             num(g["noise"]) if fb == "estimated" else "-", g["n"], c["stable"], c["marginal"],
                             c["unstable"], g["status"], num(g["rms_z"]), num(g["rms_phi"]), num(g["osc_phi"])])  # fmt: skip
        return rows

    header = ["sweep", "law, feedback", "delay [ms]", "noise scale", "flights", "stable", "marginal",
              "unstable", "majority", "median RMS z [m]", "median RMS φ [rad]", "median osc φ [rad/s]"]  # fmt: skip
    s.table("e1", "HOSM stability against the input delay", header, rows_of(used))
    checks = hosm_checks(est, true, "r = 2")
    div = sum(int(r.table["diverged"].astype(bool).sum()) for r in used)
    total = sum(len(r.table) for r in used)
    s.text(f"Diverged flights: {div} of {total}.")
    ideal = [g for g in _hosm_groups(true) if g["delay"] == 0.0] if true is not None else []
    if verdict(checks) != REPRODUCED:
        x.text("Modelling choices that matter here: the relative degree the law assumes "
               "(hosm_order; the 0.25 s rotor lag makes it 3, while the paper's Eq. 2 sliding "
               "variable and the package default use 2), its relay gains (hosm.alpha_*, not "
               "published), the 400 Hz discretisation of a discontinuous law, and which "
               "derivatives the estimator supplies.")  # fmt: skip
        if ideal and ideal[0]["status"] != "stable":
            x.text(f"With the default r = 2 the law is {ideal[0]['status']} even with perfect "
                   f"feedback and no delay (median oscillation index of φ "
                   f"{num(ideal[0]['osc_phi'], 3)} rad/s), so there is no stable baseline for a "
                   f"delay or the estimator to destabilise.")  # fmt: skip
    alt = [runs.get("hosm:r3"), runs.get("hosm:r3-true")]
    if any(alt):
        x.table("e2", "Explanation test: the r = 3 law (the relative degree the 0.25 s rotor lag "
                "gives from U to the outputs; hosm_order = 3, which also feeds back the estimated "
                "accelerations)", header, rows_of([r for r in alt if r]))  # fmt: skip
        alt_checks = hosm_checks(alt[0], alt[1], "r = 3")
        x.text("The claim's checks applied to the r = 3 sweeps (not part of the verdict, which is "
               f"for the package's default law) give **{verdict(alt_checks)}**:\n\n"
               + "\n".join(f"- [{'x' if c.passed else ' '}] {c.text}" for c in alt_checks))  # fmt: skip
        if alt[1] is not None:
            tg = _hosm_groups(alt[1])
            ok = [g["delay"] for g in tg if g["status"] == "stable"]
            bad = [g["delay"] for g in tg if g["status"] != "stable"]
            if ok and not bad:
                eg = _hosm_groups(alt[0]) if alt[0] is not None else []
                lost = sorted({g["delay"] for g in eg if g["status"] != "stable"})
                zero = sorted({g["status"] for g in eg if g["delay"] == 0.0})
                x.text(f"With perfect feedback the r = 3 law is stable at every delay swept, up to "
                       f"{num(max(ok) * 1e3)} ms: a delay alone does not destabilise it. With the "
                       f"estimator it is {'/'.join(zero) or 'not swept'} at zero delay and "
                       + (f"not stable (at some noise level) at {', '.join(num(d * 1e3) for d in lost)} ms"
                          if lost else "stable at every delay")
                       + ".")  # fmt: skip
            elif bad:
                x.text(f"With perfect feedback the r = 3 law is not stable from "
                       f"{num(min(bad) * 1e3)} ms of delay on.")  # fmt: skip
    else:
        x.text("Explanation test with the r = 3 law not run (roles `hosm:r3`, `hosm:r3-true`).")
    key = (f"r = 2, perfect feedback, no delay: {ideal[0]['status'] if ideal else '-'}; "
           f"diverged {div}/{total}")
    return ClaimResult(claim, checks, s.blocks, x.blocks, used + [r for r in alt if r], key)


# ---- (f) PID vs MFSMC ------------------------------------------------------------------------


def claim_pid_vs_mfsmc(runs: dict[str, Run]) -> ClaimResult:
    claim = CLAIMS["pid_vs_mfsmc"]
    run = runs.get("pid_vs_mfsmc")
    if run is None:
        return _missing(claim, "pid_vs_mfsmc")
    s, x = Section(), Section()
    laws = run.laws()
    s.text(f"Data: {_sources([run])}; the paper's conditions, every law on the same noise (flight "
           f"ids). RMS of the true tracking errors over the whole flight; the flights that did not "
           f"diverge.")  # fmt: skip
    rows = []
    for law in laws:
        t = run.law(law)
        ok = _ok(t)
        for d in DOFS:
            v = ok[f"rms_{d}"].to_numpy()
            e = mean_ci(v)
            q = np.percentile(v, [5, 50, 95]) if len(v) else [math.nan] * 3
            rows.append([law, SYMBOL[d], f"{len(ok)}/{len(t)}", num(e.mean), half(e), num(q[1]), num(q[0]), num(q[2])])
    s.table("f1", "RMS true tracking error per law (mean, 95% CI half-width, median, 5th and 95th percentiles)",
            ["law", "DOF", "not diverged", "mean", "±", "median", "p5", "p95"], rows)  # fmt: skip
    checks, rrows, ratios = [], [], {}
    pid = run.law("pid")
    for law in [l for l in laws if l != "pid"]:
        t = run.law(law)
        fr = float(t["diverged"].astype(bool).mean())
        checks.append(Check(f"{law} diverges in at most {DIVERGED_MAX:.0%} of the flights: "
                            f"{frac(int(t['diverged'].astype(bool).sum()), len(t))}", fr <= DIVERGED_MAX))  # fmt: skip
        pr = pid.merge(t, on="flight", suffixes=("_p", "_m"))
        pr = pr[~pr["diverged_p"].astype(bool) & ~pr["diverged_m"].astype(bool)]
        for d in DOFS:
            r, lo, hi = ratio_ci(pr[f"rms_{d}_m"], pr[f"rms_{d}_p"])
            ratios[(law, d)] = r
            ok = bool(np.isfinite(hi) and hi <= APPROACH_RATIO) if len(pr) > 1 else None
            rrows.append([law, SYMBOL[d], len(pr), num(r), num(lo), num(hi), mark(ok)])
            checks.append(Check(f"{law} RMS {SYMBOL[d]} / PID: {num(r, 3)} [{num(lo, 3)}, {num(hi, 3)}] "
                                f"(upper bound <= {APPROACH_RATIO:g})", ok))  # fmt: skip
    s.table("f2", f"ratio of mean RMS errors MFSMC / PID over paired flights, 95% bootstrap interval "
            f"('approaches or exceeds': upper bound <= {APPROACH_RATIO:g})",
            ["law", "DOF", "pairs", "ratio", "CI low", "CI high", "approaches or exceeds"], rrows)  # fmt: skip
    hw = []
    for law in [l for l in laws if l != "pid"]:
        if all((law, d) in ratios for d in ("z", "phi", "theta")):
            word = lambda d: "lower" if ratios[(law, d)] < 1 else "higher"  # noqa: E731
            same = ratios[(law, "z")] < 1 and ratios[(law, "phi")] > 1 and ratios[(law, "theta")] > 1
            hw.append(f"{law} has {word('z')} RMS z, {word('phi')} RMS φ and {word('theta')} RMS θ "
                      f"than PID ({'the hardware pattern' if same else 'not the hardware pattern'})")  # fmt: skip
    if hw:
        s.text("For comparison only (not in the verdict): the paper's hardware flights (4.4) had MFSMC "
               "better in altitude and PID better in roll and pitch. Simulated here: " + "; ".join(hw) + ".")  # fmt: skip
    x.text("Caveat: the PID gains are the package's pole-placement design (params.pid_design: all "
           "four closed-loop poles at -1/(4 τ̂) = -0.83 rad/s), not the paper's unpublished, "
           "hand-tuned gains; a faster PID would shrink its RMS errors, so the ratios measure this "
           "PID, not PID in general.")  # fmt: skip
    key = ", ".join(f"{SYMBOL[d]} {num(ratios[('mfsmc_state', d)], 2)}" for d in DOFS if ("mfsmc_state", d) in ratios)
    key = f"mfsmc_state/PID RMS ratio: {key}" if key else ""
    return ClaimResult(claim, checks, s.blocks, x.blocks, [run], key)


CLAIM_BUILDERS: tuple[Callable[[dict[str, Run]], ClaimResult], ...] = (
    claim_pid_offset, claim_mfsmc_pair, claim_mfsmc_offset, claim_lambda, claim_hosm, claim_pid_vs_mfsmc,
)


# --------------------------------------------------------------------------------------------
# Figures (small PNGs; matplotlib object API with an Agg canvas)


def _figure(w: float, h: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def figures(runs: dict[str, Run], folder: Path) -> dict[str, Path]:
    """Write the report's figures into ``folder``; claim key -> PNG path."""
    from matplotlib.ticker import MaxNLocator

    folder.mkdir(parents=True, exist_ok=True)
    out: dict[str, Path] = {}
    run = runs.get("pid_offset")
    if run is not None:
        fig = _figure(4.2, 3.4)
        ax = fig.subplots()
        groups = _pid_offset_groups(run)
        for a, m in zip(ANGLES, ("o", "s", "^")):
            pr = np.array([g[f"pred_{a}"] for g in groups])
            me = np.array([g[f"fin_{a}"].mean for g in groups])
            st = np.array([g["status"] == "stable" for g in groups])
            ax.plot(pr[st], me[st], m, ls="none", label=SYMBOL[a], alpha=0.8)
            ax.plot(pr[~st], me[~st], m, ls="none", mfc="none", color="grey")
        lim = [min(g["pred_phi"] for g in groups) * 1.2 - 0.002, 0.002]
        ax.plot(lim, lim, "k--", lw=0.8, label="-τ·b")
        ax.set_ylim(lim[0] * 1.5, 0.01)
        ax.set_xlabel("predicted -τ·b [rad]")
        ax.set_ylabel("final true angle [rad]")
        ax.set_title("(a) PID on a hover (hollow: not settled)", fontsize=9)
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
        out["pid_offset"] = folder / "pid_offset.png"
        fig.savefig(out["pid_offset"], dpi=80)
    lam_runs = [(r, runs[r]) for r in ("lambda:delay", "lambda:noise") if r in runs]
    if lam_runs:
        laws = [l for l in MFSMC_LAWS if any(l in r.laws() for _, r in lam_runs)]
        fig = _figure(6.4, 2.3 * len(lam_runs))
        axes = np.array(fig.subplots(len(lam_runs), len(laws), sharex=True, sharey=True, squeeze=False))
        for row, (role, r) in enumerate(lam_runs):
            axis = "delay.input" if role == "lambda:delay" else "sensors.noise_scale"
            vals = r.value(axis)
            for col, law in enumerate(laws):
                ax = axes[row, col]
                t = r.law(law)
                p = r.table.index.get_indexer(t.index)
                for v in sorted(set(vals[p])):
                    g = t[vals[p] == v]
                    f = g.groupby("mfsmc.lam")["status"].apply(lambda st: float((st == "stable").mean()))
                    lab = f"{num(v * 1e3)} ms" if role == "lambda:delay" else f"x{num(v)}"
                    ax.plot(f.index, f.to_numpy(), "o-", ms=3, label=lab)
                ax.set_title(f"{law}, {role}", fontsize=8)
                ax.grid(alpha=0.3)
                if col == 0:
                    ax.set_ylabel("fraction stable", fontsize=8)
                    ax.legend(title="delay" if role == "lambda:delay" else "noise", fontsize=6, title_fontsize=6)
        for ax in axes[-1]:
            ax.set_xlabel("λ [1/s]")
        out["lambda"] = folder / "lambda.png"
        fig.savefig(out["lambda"], dpi=80)
    pv = runs.get("pid_vs_mfsmc")
    if pv is not None:
        fig = _figure(7.6, 2.4)
        axes = fig.subplots(1, 4)
        for ax, dof in zip(axes, DOFS):
            for law in pv.laws():
                v = np.sort(_ok(pv.law(law))[f"rms_{dof}"].to_numpy())
                ax.step(v, np.arange(1, v.size + 1) / max(v.size, 1), where="post", label=law)
            ax.set_xlim(left=0)
            ax.xaxis.set_major_locator(MaxNLocator(3))
            ax.tick_params(labelsize=7)
            ax.set_xlabel(f"RMS {SYMBOL[dof]} [{UNIT[dof]}]", fontsize=8)
            ax.grid(alpha=0.3)
        axes[0].set_ylabel("ECDF")
        axes[0].legend(fontsize=6)
        out["pid_vs_mfsmc"] = folder / "pid_vs_mfsmc.png"
        fig.savefig(out["pid_vs_mfsmc"], dpi=80)
    return out


# --------------------------------------------------------------------------------------------
# The report


@dataclasses.dataclass
class Report:
    markdown: str
    claims: list[ClaimResult]
    runs: dict[str, Run]
    figures: dict[str, Path]


def _sweep_command(run: Run, sweep_dirs: Sequence[Path]) -> str:
    stored = run.path / "sweep.toml"
    source = None
    if stored.is_file():
        text = stored.read_text(encoding="utf-8")
        for folder in sweep_dirs:
            for f in sorted(folder.glob("*.toml")):
                if f.read_text(encoding="utf-8") == text:
                    source = str(f)
                    break
            if source:
                break
    cmd = ["mfsmc-jax", "sweep", source or "CONFIG.toml", "--out", run.label, "--quiet"]
    sets = list(run.manifest.get("overrides", []))
    if sets:
        cmd += ["--set", *sets]
    line = " ".join(shlex.quote(c) for c in cmd)
    return line if source else line + f"   # CONFIG.toml: the config stored in {run.label}/sweep.toml"


def build_report(
    dirs: Sequence[str | Path],
    out: str | Path | None = None,
    figure_dir: str | Path | None = None,
    sweep_dirs: Sequence[str | Path] = ("sweeps/paper",),
) -> Report:
    """Read the results folders and build the report (writes figures when ``figure_dir``)."""
    runs = load_runs(dirs)
    results = [b(runs) for b in CLAIM_BUILDERS]
    figs = figures(runs, Path(figure_dir)) if figure_dir is not None else {}
    out_path = Path(out) if out is not None else None

    def link(p: Path) -> str:
        base = out_path.parent if out_path is not None else Path(".")
        return os.path.relpath(p, base).replace(os.sep, "/")

    L: list[str] = []
    L.append("# Reproducing the paper's simulation study, claim by claim\n")
    L.append("Generated by `mfsmc-jax report` (mfsmc_jax/report.py) from the sweep results listed "
             "below; do not edit by hand. Paper: \"Model-Free Sliding Mode Control Algorithms "
             "including Application to a Real-World Quadrotor\" (CDSR'18, paper 112), section 4.3 "
             "and the claims collected in REFERENCE.md section 6.\n")  # fmt: skip
    L.append("To regenerate (from the repository root; every `--out` folder must be new or empty):\n")
    cmds = [_sweep_command(r, [Path(d) for d in sweep_dirs]) for r in runs.values()]
    rep = ["mfsmc-jax", "report", *[r.label for r in runs.values()]]
    if out_path is not None:
        rep += ["--out", str(out)]
    if figure_dir is None:
        rep += ["--no-figures"]
    elif out_path is None or Path(figure_dir) != _default_figure_dir(out_path):
        rep += ["--figures", str(figure_dir)]
    cmds.append(" ".join(shlex.quote(c) for c in rep))
    L.append("```sh\n" + "\n".join(cmds) + "\n```\n")

    L.append("## Summary\n")
    L.append(md_table(["claim", "paper", "verdict", "checks passed", "key numbers"], [
        [f"({c.claim.letter}) {c.claim.title}", f"§{c.claim.section}", f"**{c.verdict}**",
         f"{sum(1 for k in c.checks if k.passed)}/{sum(1 for k in c.checks if k.passed is not None)}",
         c.key_numbers] for c in results
    ]) + "\n")  # fmt: skip
    L.append("## How to read this\n")
    L.append(
        "- **Verdict rule.** Each claim is a list of yes/no checks with tolerances fixed in "
        "`mfsmc_jax/report.py` before the results were seen: **reproduced** if every check passes, "
        "**partly reproduced** if some do, **not reproduced** if none does; checks without data are "
        "left out (**not evaluated** if none is left).\n"
        f"- **Tolerances.** Offsets match a prediction within max({OFFSET_REL_TOL:.0%}, "
        f"{OFFSET_ABS_TOL * 1e3:g} mrad); an offset is present when |mean| >= {PRESENT_MIN * 1e3:g} mrad "
        f"and its 95% CI excludes 0; 'very similar' = the whole 95% CI of the paired relative "
        f"difference inside ±{SIMILAR_REL:.0%}, and the same stability class in >= {AGREE_MIN:.0%} of "
        f"paired flights; 'approach or exceed' = upper 95% bound of MFSMC/PID <= {APPROACH_RATIO:g}.\n"
        "- **Statistics.** Means ± the half-width of the 95% Student-t interval over the noise "
        "seeds; fractions k/n [95% Wilson interval]; unpaired differences with Welch intervals; "
        "ratios with a 95% paired bootstrap. RMS and final errors use the flights that did not "
        "diverge. All errors are TRUE errors (the paper's simulation metric), final_* the true "
        "error at the last tick.\n"
        "- **Stability classes** (unstable = diverged, or an error envelope growing faster than "
        "`growth_rate` above the noise floor, or an error heading for its divergence limit; "
        "marginal = bounded and not growing but the oscillation index over the last "
        "`metrics.final_window` s above its threshold; see `mfsmc_jax.stability`) are recomputed from each flight's metrics with the sweep's "
        "`[sweep.classify]` thresholds, else the package defaults (listed per sweep at the end). A "
        "grid point's class is its majority over the seeds, ties to the worse class.\n"
        "- **Which claim a folder tests** is read from the `# paper-claim: ROLE` line of its "
        "`sweep.toml` (else from the folder name), and checked against the folder's config.\n"
    )  # fmt: skip
    for c in results:
        L.append(f"## ({c.claim.letter}) {c.claim.title}\n")
        L.append(f"**Paper (§{c.claim.section}):** \"{c.claim.quote}\"\n")
        L.append(f"**Read as:** {c.claim.reading}\n")
        L.append("### Measured\n")
        L.extend(b + "\n" for b in c.body)
        if c.claim.key in figs:
            L.append(f"![{c.claim.key}]({link(figs[c.claim.key])})\n")
        L.append("### Checks\n")
        L.append("\n".join(f"- [{'x' if k.passed else ' '}] {k.text}" + (" (no data)" if k.passed is None else "")
                           for k in c.checks) + "\n" if c.checks else "No checks could be evaluated.\n")  # fmt: skip
        L.append(f"**Verdict: {c.verdict}.**\n")
        if c.explain:
            L.append("### Explanation and explanation tests\n")
            L.extend(b + "\n" for b in c.explain)
    used = {id(r) for c in results for r in c.runs}
    L.append("## Sweeps\n")
    L.append(md_table(["folder", "role", "found by", "controllers", "flights", "flight [s]", "run time [s]",
                       "device", "config hash", "osc_att / osc_z", "status changed"], [
        [f"`{r.label}`", r.role.name, r.found_by, ", ".join(r.laws()), len(r.table), num(r.sweep.config.duration),
         num(r.manifest.get("seconds_this_run", math.nan)), r.manifest.get("device", "?"),
         f"`{r.manifest.get('config_hash', '?')}`",
         f"{num(r.sweep.classify.osc_att)} / {num(r.sweep.classify.osc_z)}", r.reclassified] for r in runs.values()
    ]) + "\n")  # fmt: skip
    L.append("'status changed': flights whose class stored in results.parquet differs from the "
             "class recomputed with the thresholds listed (the package defaults changed after the "
             "sweep ran); the report uses the recomputed classes.\n")  # fmt: skip
    L.append("## What the growth-aware classes changed\n")
    L.append("Before the envelope growth and drift of each error were measured, a flight was "
             "unstable only when it hit a divergence limit and marginal when its final-window "
             "oscillation index was high. The rows below count, per sweep, the flights that the "
             "growth rule (envelope growing faster than `growth_rate` above the noise floor) or "
             "the drift rule (heading for a divergence limit within `limit_horizon`) moved to "
             "another class; sweeps without such flights are left out.\n")  # fmt: skip
    rows = [[f"`{r.label}`", *g] for r in runs.values() if r.growth_changes is not None
            for g in r.growth_changes.itertuples(index=False)]  # fmt: skip
    L.append(md_table(["folder", "controller", "was", "now", "cause", "flights"], rows) + "\n"
             if rows else "No flight changed class.\n")  # fmt: skip
    total = sum(float(r.manifest.get("seconds_this_run") or 0.0) for r in runs.values())
    L.append(f"Total sweep run time {num(total, 3)} s (as recorded in the manifests; compile "
             f"included, compilation cache as it was). Package {_versions(runs)}.\n")  # fmt: skip
    unused = [r.label for r in runs.values() if id(r) not in used]
    if unused:
        L.append("Folders read but not used by any claim: " + ", ".join(unused) + "\n")
    return Report("\n".join(L), results, runs, figs)


def _versions(runs: dict[str, Run]) -> str:
    v = sorted({f"mfsmc_jax {r.manifest.get('package_version')}, jax {r.manifest.get('jax_version')}"
                for r in runs.values()})  # fmt: skip
    return "; ".join(v)


def _default_figure_dir(out: Path) -> Path:
    return out.parent / "img" / "report"


def write_report(
    dirs: Sequence[str | Path], out: str | Path, figure_dir: str | Path | None | bool = True
) -> Report:
    """Build the report and write it to ``out``; figures into ``figure_dir`` (True: the default
    ``<out folder>/img/report``; None or False: none)."""
    out = Path(out)
    if figure_dir is True:
        figure_dir = _default_figure_dir(out)
    elif figure_dir is False:
        figure_dir = None
    rep = build_report(dirs, out, figure_dir)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(rep.markdown, encoding="utf-8")
    return rep
