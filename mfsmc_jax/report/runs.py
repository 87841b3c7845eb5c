"""Results folders: which claim each one tests (its role), reading it and checking it.

Which claim a folder tests
--------------------------
Every results folder plays one *role* (:class:`Role`; each claim module lists its own, and the
registry :data:`mfsmc_jax.report.claims.ROLES` collects them): a claim, and optionally a variant
after a colon (``pid_offset`` is the main test of claim (a), ``pid_offset:trajectory`` an
explanation test of it). The role is read, in this order, from

1. a comment line ``# paper-claim: ROLE`` in ``DIR/sweep.toml``, the copy of the sweep config
   that ``mfsmc-jax sweep`` stores with its results (comments are not part of the sweep schema,
   so the line does not change the config or its hash, and it travels with the folder), or in
   ``DIR/tune.toml``, the copy ``mfsmc-jax tune`` stores; a tune config serves every law, so its
   role is the marker plus ``-<controller>`` of the run (``pid_vs_mfsmc:tune`` tuned for ``pid``
   plays ``pid_vs_mfsmc:tune-pid``);
2. the folder's name, with the colon written as a dash (``out/paper/pid_offset-trajectory``).

A *tune* role (``Role.kind``) reads a ``mfsmc-jax tune --out DIR`` folder instead of a sweep's:
its table is the held-out flights (``holdout.parquet``: the starting and the tuned gains, column
``gains``), its ``history`` the search's.

The role then states what the folder must contain (controllers, grid axes, static settings such
as ``feedback = "true"``, a hover or a manoeuvring trajectory); a folder that does not is an
error, so a renamed or edited sweep cannot silently feed the wrong claim. Folders whose role is
missing are reported as "not run"; a claim without its main data is "not evaluated".

The stability classes of the flights are recomputed on reading (:func:`load_run`), with
:func:`mfsmc_jax.analysis.stability.classify_causes` and the sweep's own thresholds.
"""

from __future__ import annotations

import dataclasses
import json
import re
import shlex
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, cast

import numpy as np
import pandas as pd

from mfsmc_jax.analysis.stability import classify_causes, rms_population
from mfsmc_jax.config import ConfigError
from mfsmc_jax.config import tune as tcfg
from mfsmc_jax.engine import results
from mfsmc_jax.engine.sweep import sweep_from_manifest
from mfsmc_jax.params import get_path

MARKER = re.compile(r"^[ \t]*#[ \t]*paper-claim:[ \t]*(\S+)[ \t]*$", re.MULTILINE)
GROWTH_COLUMNS = ("growth_", "tail_std_", "t_limit_", "tail_frac_")


@dataclasses.dataclass(frozen=True)
class Role:
    """What one results folder is for, and what it must contain."""

    name: str  # claim[:variant]
    purpose: str
    controllers: tuple[str, ...] = ()  # every one of these must be in the sweep
    axes: tuple[str, ...] = ()  # every one of these must be a grid axis
    settings: tuple[tuple[str, Any], ...] = ()  # SimConfig fields that must have these values
    hover: bool | None = None  # True: constant-hover trajectory required; False: manoeuvres
    one_of: tuple[str, tuple[str, ...]] | None = None  # (what, controllers): at least one of them
    kind: str = "sweep"  # "sweep": a `mfsmc-jax sweep` folder; "tune": a `mfsmc-jax tune` folder
    verdict: bool = True  # False: shown beside the claim, no check reads it (missing: no mark)

    @property
    def claim(self) -> str:
        return self.name.split(":")[0]

    @property
    def dirname(self) -> str:
        return self.name.replace(":", "-")


@dataclasses.dataclass
class Run:
    """One results folder, with the role it plays."""

    role: Role
    path: Path
    label: str  # the folder as given on the command line
    table: pd.DataFrame
    manifest: dict
    sweep: Any  # mfsmc_jax.engine.sweep.Sweep
    found_by: str  # "marker" or "folder name"
    reclassified: int = 0  # flights whose stored status differs from the classification used
    growth_changes: pd.DataFrame | None = None  # flights whose class the growth rules changed
    history: pd.DataFrame | None = None  # a tune run's search history (history.parquet)

    def value(self, path: str) -> np.ndarray:
        """Per-row value of a parameter: its column if it is a sweep axis, else the base value."""
        if path in self.table.columns:
            return self.table[path].to_numpy(dtype=np.float64)
        return np.full(len(self.table), float(get_path(self.sweep.params, path)))

    def law(self, name: str) -> pd.DataFrame:
        return cast(pd.DataFrame, self.table[self.table["controller"] == name])

    def laws(self) -> list[str]:
        return list(dict.fromkeys(self.table["controller"]))


def not_diverged(t: pd.DataFrame) -> pd.DataFrame:
    """The flights of a table that did not diverge, the package's RMS population
    (:func:`mfsmc_jax.analysis.stability.rms_population`): RMS and final errors use only these."""
    return cast(pd.DataFrame, t[rms_population(t).mask])


def close_to(a, v) -> np.ndarray:
    """Which values of ``a`` equal ``v``, to a relative 1e-6 (grid values read back from a table)."""
    return np.isclose(np.asarray(a, np.float64), v, rtol=1e-6, atol=1e-12)


def is_hover(params) -> bool:
    tr = params.trajectory
    return all(not (d.steps or d.ramps or d.sines) for d in tr)


def _roles(roles: Mapping[str, Role] | None) -> Mapping[str, Role]:
    if roles is not None:
        return roles
    from mfsmc_jax.report.claims import ROLES

    return ROLES


def identify(path: Path, roles: Mapping[str, Role] | None = None) -> tuple[Role, str]:
    """The role of a results folder: its ``# paper-claim:`` line, else its name. ``roles``: the
    roles to recognise (default: every claim's, :data:`mfsmc_jax.report.claims.ROLES`)."""
    roles = _roles(roles)
    for toml in (path / "sweep.toml", path / "tune.toml"):
        if not toml.is_file():
            continue
        found = MARKER.findall(toml.read_text(encoding="utf-8"))
        if len(set(found)) > 1:
            raise ConfigError(f"{toml}: several '# paper-claim:' lines ({', '.join(found)})")
        if found:
            name = found[0]
            if toml.name == "tune.toml" and (path / "manifest.json").is_file():
                controller = json.loads((path / "manifest.json").read_text(encoding="utf-8")).get(
                    "controller"
                )
                name = f"{name}-{controller}"
            if name not in roles:
                raise ConfigError(
                    f"{toml}: '# paper-claim: {name}': unknown role; allowed: " + ", ".join(roles)
                )
            return roles[name], "marker"
    by_dir = {r.dirname: r for r in roles.values()}
    if path.name in by_dir:
        return by_dir[path.name], "folder name"
    raise ConfigError(
        f"{path}: cannot tell which claim this folder tests: no '# paper-claim: ROLE' line in "
        f"its sweep.toml and its name is not a role; allowed names: {', '.join(by_dir)}"
    )


def load_run(text: str | Path, roles: Mapping[str, Role] | None = None) -> Run:
    """Read, identify and check one results folder (a sweep's, or a tune's for a tune role)."""

    path = Path(text)
    if (path / "history.parquet").is_file() and (path / "manifest.json").is_file():
        role, found_by = identify(path, roles)
        if role.kind == "tune":
            return _load_tune_run(path, str(text), role, found_by)
    unfinished = results.unfinished_sweep(path)
    if unfinished is not None:
        raise ConfigError(f"{text}: {unfinished}")
    if not (path / "results.parquet").is_file() or not (path / "manifest.json").is_file():
        raise ConfigError(
            f"{text}: no results.parquet and manifest.json there; allowed: a folder "
            "written by `mfsmc-jax sweep --out DIR` (after the sweep has finished)"
        )
    role, found_by = identify(path, roles)
    if role.kind != "sweep":
        raise ConfigError(
            f"{text}: found by its {found_by} to be '{role.name}', a `mfsmc-jax tune` folder; it is not one"
        )
    manifest = results.load_manifest(path)
    sweep = sweep_from_manifest(manifest)
    table = results.load_results(path)
    problems = []
    laws = set(table["controller"])
    missing = [c for c in role.controllers if c not in laws]
    if missing:
        problems.append(f"controllers {', '.join(missing)} missing")
    if role.one_of is not None and not laws & set(role.one_of[1]):
        problems.append(f"no {role.one_of[0]} controller")
    grid = {a.path for a in sweep.grid}
    missing = [a for a in role.axes if a not in grid]
    if missing:
        problems.append(f"grid axes {', '.join(missing)} missing")
    for key, want in role.settings:
        have = getattr(sweep.config, key)
        if have != want:
            problems.append(f"{key} = {have!r} (needs {want!r})")
    if role.hover is not None and is_hover(sweep.params) != role.hover:
        problems.append(
            "needs a constant-hover trajectory"
            if role.hover
            else "needs a trajectory with manoeuvres, not a hover"
        )
    if problems:
        raise ConfigError(
            f"{text}: found by its {found_by} to be '{role.name}' "
            f"({role.purpose}), but: {'; '.join(problems)}"
        )
    # The classes are derived from the metrics; recompute them with the sweep's thresholds (its
    # [sweep.classify], else the package defaults now), so that a change of the defaults after
    # the sweep ran cannot leave the report on stale classes.
    stored = table["status"].astype(str).to_numpy()
    table = table.copy()
    status, cause = classify_causes(table, sweep.classify)
    table["status"] = status.astype(str).to_numpy()
    table["cause"] = cause.astype(str).to_numpy()
    changed = int((stored != table["status"].to_numpy()).sum())
    return Run(
        role,
        path,
        str(text),
        table,
        manifest,
        sweep,
        found_by,
        changed,
        growth_changes(table, sweep.classify),
    )


def _load_tune_run(path: Path, text: str, role: Role, found_by: str) -> Run:
    """A tune folder: its held-out flights as the table, the held-out sweep as the sweep."""

    manifest = results.load_manifest(path)
    holdout = path / "holdout.parquet"
    if not holdout.is_file():
        raise ConfigError(
            f"{text}: found by its {found_by} to be '{role.name}' ({role.purpose}), but it has no "
            "holdout.parquet; allowed: a tune run with held-out flights (tune.holdout_seeds > 0)"
        )
    law = str(manifest.get("controller"))
    problems = (
        [f"controller {law!r} (needs one of {', '.join(role.controllers)})"]
        if law not in role.controllers
        else []
    )
    if not manifest.get("finished", False):
        problems.append("the search was interrupted")
    if problems:
        raise ConfigError(
            f"{text}: found by its {found_by} to be '{role.name}' ({role.purpose}), but: {'; '.join(problems)}"
        )
    tune = tcfg.tune_from_table(manifest["config"], law, int(manifest["budget"]), int(manifest["seed"]))
    assert tune.holdout is not None
    table = pd.read_parquet(holdout)
    stored = table["status"].astype(str).to_numpy()
    status, cause = classify_causes(table, tune.holdout.classify)
    table = table.assign(status=status.astype(str).to_numpy(), cause=cause.astype(str).to_numpy())
    changed = int((stored != table["status"].to_numpy()).sum())
    history = pd.read_parquet(path / "history.parquet")
    return Run(
        role,
        path,
        text,
        table,
        manifest,
        tune.holdout,
        found_by,
        changed,
        growth_changes(table, tune.holdout.classify),
        history,
    )


def growth_changes(table: pd.DataFrame, classify) -> pd.DataFrame:
    """Flights whose class differs between the oscillation-only rules (divergence, oscillation
    index: the classes before growth and drift were measured) and the current ones, counted by
    (controller, old class, new class, cause)."""

    legacy = cast(pd.DataFrame, table[[c for c in table.columns if not c.startswith(GROWTH_COLUMNS)]])
    old, _ = classify_causes(legacy, classify)
    diff = table[old.to_numpy() != table["status"].to_numpy()].assign(old=old)
    cols = ["controller", "old", "status", "cause"]
    if diff.empty:
        return pd.DataFrame(columns=cols + ["flights"])
    sizes = cast(pd.Series, diff.groupby(cols, sort=False).size())
    return sizes.rename("flights").reset_index()


def load_runs(dirs: Iterable[str | Path], roles: Mapping[str, Role] | None = None) -> dict[str, Run]:
    """Read every folder (:func:`load_run`); role name -> run. A role given twice is an error."""
    runs: dict[str, Run] = {}
    for d in dirs:
        run = load_run(d, roles)
        if run.role.name in runs:
            raise ConfigError(f"{d}: role '{run.role.name}' given twice (also {runs[run.role.name].label})")
        runs[run.role.name] = run
    return runs


def sweep_command(run: Run, sweep_dirs: Sequence[Path]) -> str:
    """The shell command that regenerates a run: its config is looked up, by content, among the
    ``*.toml`` files of ``sweep_dirs`` (else named CONFIG.toml, with a note where it is stored)."""
    stored = run.path / ("tune.toml" if run.role.kind == "tune" else "sweep.toml")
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
    if run.role.kind == "tune":
        m = run.manifest
        cmd = ["mfsmc-jax", "tune", source or "CONFIG.toml", "--controller", str(m.get("controller"))]
        cmd += ["--out", run.label, "--budget", str(m.get("budget")), "--seed", str(m.get("seed")), "--quiet"]
    else:
        cmd = ["mfsmc-jax", "sweep", source or "CONFIG.toml", "--out", run.label, "--quiet"]
    sets = list(run.manifest.get("overrides", []))
    if sets:
        cmd += ["--set", *sets]
    line = " ".join(shlex.quote(c) for c in cmd)
    return line if source else line + f"   # CONFIG.toml: the config stored in {run.label}/{stored.name}"


PAPER_TUNE_BUDGET = 4096  # the budget of the tune runs the shipped report reads (their configs' header)


def missing_command(role: Role, sweep_dirs: Sequence[Path], out: str = "out/paper") -> str:
    """The command that makes the folder a missing ``role`` reads, into ``out/<role.dirname>``:
    a ``mfsmc-jax sweep`` (or, for a tune role ``CLAIM:tune-LAW``, a ``mfsmc-jax tune
    --controller LAW``) of the config among ``sweep_dirs`` whose ``# paper-claim:`` line names the
    role (CONFIG.toml when none does)."""
    tune = role.kind == "tune"
    marker, _, law = role.name.rpartition("-") if tune else (role.name, "", "")
    source = "CONFIG.toml"
    for folder in sweep_dirs:
        for f in sorted(Path(folder).glob("*.toml")):
            if marker in MARKER.findall(f.read_text(encoding="utf-8")):
                source = str(f)
                break
        if source != "CONFIG.toml":
            break
    dest = f"{out}/{role.dirname}"
    if tune:
        cmd = ["mfsmc-jax", "tune", source, "--controller", law, "--out", dest]
        cmd += ["--budget", str(PAPER_TUNE_BUDGET), "--quiet"]
    else:
        cmd = ["mfsmc-jax", "sweep", source, "--out", dest, "--quiet"]
    return " ".join(shlex.quote(c) for c in cmd)
