# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # The paper's simulation claims, checked over many noise seeds
#
# "Model-Free Sliding Mode Control Algorithms including Application to a Real-World Quadrotor"
# (CDSR'18, paper 112), section 4.3, flies each law once under a 3 ms input delay and a
# 0.01 rad/s gyro bias. The shipped sweeps in `sweeps/paper/` test its claims over many seeds;
# this notebook reads their results:
#
#     mfsmc-jax sweep sweeps/paper/lambda-delay.toml --out out/paper/lambda-delay
#     mfsmc-jax sweep sweeps/paper/mfsmc_pair.toml --out out/paper/mfsmc_pair
#     mfsmc-jax sweep sweeps/paper/pid_vs_mfsmc.toml --out out/paper/pid_vs_mfsmc
#     mfsmc-jax sweep sweeps/paper/pid_offset-trajectory.toml --out out/paper/pid_offset-trajectory
#
# `PAPER_RESULTS` (below, or the environment variable `MFSMC_PAPER_RESULTS`) is the folder that
# holds those results folders. A sweep whose results are missing there is run here in a small
# version (fewer seeds) so that the notebook always executes; `MFSMC_NOTEBOOK_SMALL=1` makes that
# version tiny (2 s flights, one or two laws: the test suite does that, and the numbers then
# mean nothing). The last section summarises any other paper sweep found in `PAPER_RESULTS`.

# %%
# %matplotlib inline
import os
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd

import mfsmc_jax
from mfsmc_jax import plotting as plots
from mfsmc_jax.analysis.stability import rms_population
from mfsmc_jax.engine import results, sweep
from mfsmc_jax.runtime import enable_compilation_cache


def repo_root() -> Path:
    """The checkout holding sweeps/ (from the working directory up, else beside the package)."""
    for d in (Path.cwd(), *Path.cwd().parents):
        if (d / "sweeps" / "quick.toml").is_file():
            return d
    return Path(mfsmc_jax.__file__).resolve().parents[1]


ROOT = repo_root()
PAPER_RESULTS = Path(os.environ.get("MFSMC_PAPER_RESULTS", ROOT / "out" / "paper"))
SMALL = os.environ.get("MFSMC_NOTEBOOK_SMALL") == "1"
OUT = Path(os.environ.get("MFSMC_NOTEBOOK_OUT", ROOT / "out" / "notebooks"))
OUT = OUT / ("paper_study-small" if SMALL else "paper_study")
FIGURES = OUT / "figures"
enable_compilation_cache()

# What the small version of each sweep changes in its [sweep] table. The tiny versions (SMALL)
# all fly the same static configuration and chunk size, so each law compiles once.
SMALLER = {
    "lambda-delay": {"seeds": 2},
    "mfsmc_pair": {"seeds": 16},
    "pid_vs_mfsmc": {"seeds": 16},
    "pid_offset-trajectory": {"seeds": 2},
}
TINY = {
    "lambda-delay": {
        "seeds": 2,
        "controllers": ["mfsmc_state"],
        "grid": {"mfsmc.lam": [1.0, 2.0, 4.0], "delay.input": [0.0, 0.003]},
    },
    "mfsmc_pair": {"seeds": 3},
    "pid_vs_mfsmc": {"seeds": 3, "controllers": ["pid", "mfsmc_state"]},
    "pid_offset-trajectory": {"seeds": 2, "grid": {"sensors.gyro_bias_scale": [0.0, 1.0]}},
}
# The shipped sweeps are the package defaults (the paper's conditions) plus these [sweep]
# tables; used only where a sweeps/paper/<name>.toml is not in this checkout.
SHIPPED = {
    "lambda-delay": {
        "controllers": ["mfsmc_input", "mfsmc_state"],
        "seeds": 8,
        "seed": 41,
        "grid": {"mfsmc.lam": {"linspace": [0.5, 4.0, 8]}, "delay.input": [0.0, 0.003, 0.006, 0.01]},
    },
    "mfsmc_pair": {"controllers": ["mfsmc_input", "mfsmc_state"], "seeds": 256, "seed": 21},
    "pid_vs_mfsmc": {"controllers": ["pid", "mfsmc_input", "mfsmc_state"], "seeds": 256, "seed": 61},
    "pid_offset-trajectory": {
        "controllers": ["pid"],
        "seeds": 16,
        "seed": 12,
        "grid": {"sensors.gyro_bias_scale": [0.0, 1.0, 2.0]},
    },
}


def shipped_config(name: str) -> dict:
    path = ROOT / "sweeps" / "paper" / f"{name}.toml"
    if path.is_file():
        return tomllib.loads(path.read_text(encoding="utf-8"))
    return {"scenario": {"duration": 10.0}, "sweep": dict(SHIPPED[name])}


def load_or_run(name: str) -> tuple[pd.DataFrame, Path]:
    """The results of sweep ``name`` from PAPER_RESULTS, else of a small version run now."""
    folder = PAPER_RESULTS / name
    if (folder / "results.parquet").is_file():
        print(f"{name}: reading {folder}")
        return results.load_results(folder), folder
    raw = shipped_config(name)
    raw["sweep"].update((TINY if SMALL else SMALLER)[name])
    if SMALL:
        raw["scenario"]["duration"] = 2.0
        raw["sweep"]["chunk_size"] = 12
    folder = OUT / name
    print(f"{name}: no results in {PAPER_RESULTS / name}; running a small version into {folder}")
    sw = sweep.sweep_from_table(raw)
    chunk = sw.chunk_size if SMALL else min(sw.chunk_size, sw.flights_per_controller)
    return sweep.run_sweep(sw, folder, resume=True, chunk_size=chunk, progress=not SMALL), folder


# %% [markdown]
# ## Claim (d): lambda = 1 works, lambda = 2 is marginal, larger lambda is unstable
#
# Section 4.3: "the system becomes marginally stable with unacceptable oscillations for a value
# of lambda = 2 and completely unstable for larger values" (at the 3 ms delay). The fraction of
# seeds stable over lambda x input delay, for each MFSMC law:

# %%
lam_table, _ = load_or_run("lambda-delay")
sm = plots.stability_map(lam_table, "mfsmc.lam", "delay.input", title="claim (d): lambda x delay")
plots.save(sm, FIGURES / "lambda_delay_stability", ["png"])
sm.figure

# %% [markdown]
# At 3 ms, per law and lambda: the share of each class next to what the paper reports.


# %%
def paper_says(lam: float) -> str:
    return "works" if lam <= 1.0 else ("marginal" if lam <= 2.0 else "unstable")


at3 = lam_table[np.isclose(lam_table["delay.input"], 0.003)]
shares = (
    at3.groupby(["controller", "mfsmc.lam"], sort=False)["status"]
    .value_counts(normalize=True)
    .unstack(fill_value=0.0)
    .reindex(columns=list(sweep.STATUSES), fill_value=0.0)
)
shares["most flights"] = shares[list(sweep.STATUSES)].idxmax(axis=1)
shares["paper (one run)"] = [paper_says(lam) for _, lam in shares.index]
shares

# %%
rm = plots.rms_map(
    lam_table,
    "mfsmc.lam",
    "delay.input",
    "osc_phi",
    "median",
    statuses=("stable", "marginal"),
    title="roll oscillation of the bounded flights",
)
plots.save(rm, FIGURES / "lambda_delay_osc_phi", ["png"])
rm.figure

# %% [markdown]
# ## Claim (b): the input- and state-based MFSMC laws perform "very similarly"
#
# Both laws fly the same flights (same noise): the relative difference of their RMS errors,
# flight by flight, over the flights neither law diverged on (as the report's claim (b)).

# %%
pair, _ = load_or_run("mfsmc_pair")
a = pair[pair.controller == "mfsmc_input"].set_index("flight")
b = pair[pair.controller == "mfsmc_state"].set_index("flight")
both = a.index[~a.diverged & ~b.loc[a.index].diverged]
dofs = ["rms_z", "rms_phi", "rms_theta", "rms_psi"]
rel = (a.loc[both, dofs] - b.loc[both, dofs]) / b.loc[both, dofs]
print(
    f"{len(both)} of {len(a)} flights diverged under neither law ({len(a) - len(both)}, "
    f"{(len(a) - len(both)) / max(len(a), 1):.0%}, left out); status agreement: "
    f"{(a.status == b.loc[a.index].status).mean():.0%}"
)
rel.describe().loc[["mean", "50%", "min", "max"]]

# %%
dist = plots.rms_distribution(pair, "rms_z", kind="ecdf", title="claim (b): the two MFSMC laws")
plots.save(dist, FIGURES / "mfsmc_pair_rms_z_ecdf", ["png"])
dist.figure

# %% [markdown]
# ## Claim (f): MFSMC performs comparably to PID
#
# RMS of the true tracking errors (the paper's figure of merit) under the paper's conditions,
# every law on the same noise; the flights that did not diverge (the package's RMS population),
# the diverged ones counted beside the medians.

# %%
base, _ = load_or_run("pid_vs_mfsmc")
bars = plots.status_bars(base, title="claim (f): status by law")
plots.save(bars, FIGURES / "pid_vs_mfsmc_status", ["png"])
for law, g in base.groupby("controller", sort=False):
    print(law, rms_population(g).label)
base[rms_population(base).mask].groupby("controller", sort=False)[dofs].median()

# %%
for metric in dofs:
    dist = plots.rms_distribution(
        base, metric, by="controller", kind="violin", title=f"claim (f): {plots.label(metric)}"
    )
    plots.save(dist, FIGURES / f"pid_vs_mfsmc_{metric}_violin", ["png"])
dist.figure

# %% [markdown]
# ## Claim (a): the PID's Euler angles settle to -0.01 rad (the gyro bias)
#
# The final true angle errors of PID against the gyro bias scale (x 0.01 rad/s) on the default
# trajectory; `sweeps/paper/pid_offset.toml` repeats this on a long hover, where no tracking lag
# hides the offset.

# %%
offset, _ = load_or_run("pid_offset-trajectory")
finals = ["final_phi", "final_theta", "final_psi"]
offset.groupby("sensors.gyro_bias_scale")[finals].agg(["median", "std"]).round(4)

# %% [markdown]
# ## Every other paper sweep found in PAPER_RESULTS
#
# Status by law and, where the sweep has grid axes, the stability map of the first two (or of
# the one, against the law).

# %%
shown = {"lambda-delay", "mfsmc_pair", "pid_vs_mfsmc", "pid_offset-trajectory"}
others = sorted(p for p in PAPER_RESULTS.glob("*/results.parquet") if p.parent.name not in shown)
for path in others:
    table = results.load_results(path.parent)
    grid = list(results.load_manifest(path.parent)["config"]["sweep"].get("grid", {}))
    print(path.parent.name)
    print(sweep.summary(table).to_string(float_format=lambda v: f"{v:.4g}"))
    if grid:
        x, y = (grid[0], grid[1]) if len(grid) > 1 else (grid[0], "controller")
        sm = plots.stability_map(table, x, y, title=path.parent.name)
        plots.save(sm, FIGURES / f"{path.parent.name}_stability", ["png"])
print(f"{len(others)} other paper sweep(s) in {PAPER_RESULTS}")
