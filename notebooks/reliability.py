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
# # How likely is failure: exploring an estimate's flights
#
# Reads the folder of an estimate, by default one of `sweeps/estimate_mass.toml` (mass, sensor
# noise level and rotor lag uncertain, every flight its own noise):
#
#     mfsmc-jax estimate sweeps/estimate_mass.toml --controller mfsmc_state --out out/estimate_mfsmc
#
# and, for the sensitivity bars at the end, a sensitivity run of the same distribution:
#
#     mfsmc-jax sensitivity sweeps/estimate_mass.toml --controller mfsmc_state --out out/sensitivity_mfsmc
#
# Set `MFSMC_ESTIMATE` (`MFSMC_SENSITIVITY`) to another folder to explore that one. When the folder
# holds no finished run, the notebook runs one itself (shorter flights, a smaller budget), so that
# it always executes; `MFSMC_NOTEBOOK_SMALL=1` makes those runs tiny (the test suite does that).

# %%
# %matplotlib inline
import json
import os
from pathlib import Path

import numpy as np
import pandas as pd

import mfsmc_jax
from mfsmc_jax.config.estimate import load_estimate
from mfsmc_jax.config.sensitivity import load_sensitivity
from mfsmc_jax.engine import estimate as engine
from mfsmc_jax.engine import sensitivity as sens_engine
from mfsmc_jax.outputs import estimate as outputs
from mfsmc_jax.outputs import sensitivity as sens_outputs
from mfsmc_jax.plotting.estimate import convergence_figure, failures_figure
from mfsmc_jax.plotting.sensitivity import sobol_bars
from mfsmc_jax.runtime import enable_compilation_cache, versions


def repo_root() -> Path:
    """The checkout holding sweeps/ (from the working directory up, else beside the package)."""
    for d in (Path.cwd(), *Path.cwd().parents):
        if (d / "sweeps" / "estimate_mass.toml").is_file():
            return d
    return Path(mfsmc_jax.__file__).resolve().parents[1]


ROOT = repo_root()
SMALL = os.environ.get("MFSMC_NOTEBOOK_SMALL") == "1"
FOLDER = Path(os.environ.get("MFSMC_ESTIMATE", ROOT / "out" / "estimate_mfsmc"))
SENS_FOLDER = Path(os.environ.get("MFSMC_SENSITIVITY", ROOT / "out" / "sensitivity_mfsmc"))
OUT = Path(os.environ.get("MFSMC_NOTEBOOK_OUT", ROOT / "out" / "notebooks"))
OUT = OUT / ("reliability-small" if SMALL else "reliability")
enable_compilation_cache()

# %% [markdown]
# ## Load, or run a small estimate

# %%
CONFIG = ROOT / "sweeps" / "estimate_mass.toml"
if (FOLDER / "estimate.json").is_file():
    folder = FOLDER
else:
    folder = OUT / "estimate"
    if not (folder / "estimate.json").is_file():
        # small: 1 s flights, a few batches; otherwise 3 s flights and the config's budget
        overrides = ["duration=1.0", "estimate.batch=64"] if SMALL else ["duration=3.0"]
        budget = 256 if SMALL else None
        job = load_estimate(CONFIG, "mfsmc_state", "importance", budget, None, 0, overrides)
        run = engine.run(job, folder, log=print, resume=folder.exists())
        outputs.write_outputs(run, folder, versions())
        print(outputs.summary(run))
record = json.loads((folder / "estimate.json").read_text())
flights = pd.read_parquet(folder / "flights.parquet")
print(
    f"P({record['event']}) = {record['p_fail']:.3g}, 95% interval [{record['ci_low']:.3g}, "
    f"{record['ci_high']:.3g}], {record['flights']} flights by {record['method']}"
)

# %% [markdown]
# ## Where the failures lie
#
# The failing flights (red) against the distribution (grey); on the diagonal, each parameter's
# law against the failing flights' histogram (weighted by their importance weights: the law of
# the parameters given failure).

# %%
FIG = OUT / "figures"
FIG.mkdir(parents=True, exist_ok=True)
job = load_estimate(CONFIG, "mfsmc_state")
axes = [a for a in job.sweep.random if a.path in flights]
fig = failures_figure(flights, axes, title="where the failures lie")
fig.figure.savefig(FIG / "failures.png", dpi=110)
failed = flights[flights["failed"]]
print(f"{len(failed)} failing flights of {len(flights)}")
if len(failed):
    print(failed[[a.path for a in axes] + ["cause"]].describe().loc[["mean", "min", "max"]])

# %% [markdown]
# ## How the estimate converged
#
# The estimate and its 95% interval after each batch (importance sampling: after each batch
# drawn from the frozen proposal; its adaptation generations carry no estimate).

# %%
conv = convergence_figure(record["history"], title="estimate against flights spent")
conv.figure.savefig(FIG / "convergence.png", dpi=110)
pd.DataFrame(record["history"])

# %% [markdown]
# ## The failure rate along one parameter
#
# The flights' failure fraction by bins of the mass (importance-weighted where the method weighs:
# the conditional probability of failure given the mass, as far as these flights tell it).

# %%
path = axes[0].path
w = flights["weight"].fillna(1.0).to_numpy() if "weight" in flights else np.ones(len(flights))
bins = pd.cut(flights[path], 8)
rate = (
    pd.DataFrame({"bin": bins, "w": w, "wf": w * flights["failed"]})
    .groupby("bin", observed=True)[["w", "wf"]]
    .sum()
)
rate["failure fraction"] = rate["wf"] / rate["w"]
rate[["failure fraction"]]

# %% [markdown]
# ## Which parameter drives it: the sensitivity bars
#
# Sobol' indices of the failure indicator (`unstable`) and the altitude RMS over the same
# distribution (`mfsmc-jax sensitivity` reads the estimate's config and leaves its `[estimate]`
# table alone): `S1`, the share of the variance a parameter explains alone, `ST`, with its
# interactions; `noise` is the flight's noise realisation. Without a finished run in
# `MFSMC_SENSITIVITY` the notebook flies a small design (256 rows of the config's 10 s flights, 1,536
# flights; in small mode 16 rows of 1 s, too few to read anything from but the figure).

# %%
if (SENS_FOLDER / "sobol.parquet").is_file():
    sens_folder = SENS_FOLDER
else:
    sens_folder = OUT / "sensitivity"
    if not (sens_folder / "sobol.parquet").is_file():
        # small: the estimate's 1 s flights in chunks of its 64-flight batches (one kernel for both)
        d = len(load_estimate(CONFIG, "mfsmc_state").paths)
        rows = 16 if SMALL else 256
        sens = load_sensitivity(
            CONFIG,
            "mfsmc_state",
            budget=rows * (d + 3),
            metrics=["unstable", "rms_z"],
            seed=0,
            overrides=["duration=1.0"] if SMALL else [],
        )
        srun = sens_engine.run(
            sens, sens_folder, resume=sens_folder.exists(), chunk_size=64 if SMALL else None, progress=False
        )
        sens_outputs.write_outputs(srun, sens_folder, versions())
        print(sens_engine.summary(srun))
sobol = pd.read_parquet(sens_folder / "sobol.parquet")
shown = [m for m in ("unstable", "rms_z") if m in set(sobol["metric"])] or None
bars = sobol_bars(sobol, shown, title="Sobol' indices, 95% bootstrap intervals")
bars.figure.savefig(FIG / "sobol.png", dpi=110)
sobol[sobol["metric"].isin(shown or sobol["metric"].unique())].round(3)
