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
# # Exploring a results table: slicing with pandas, comparing control laws
#
# Reads the results of a sweep, by default `sweeps/quick.toml` (PID and both MFSMC laws over
# input delay x sensor noise):
#
#     mfsmc-jax sweep sweeps/quick.toml --out out/quick      (the README set-up command does this)
#
# Set `MFSMC_RESULTS` to another results folder to explore that one. When the folder holds no
# finished sweep, the notebook runs a small version of `quick.toml` itself (fewer seeds, shorter
# flights) so that it always executes. `MFSMC_NOTEBOOK_SMALL=1` makes that version tiny (the
# test suite does that).

# %%
# %matplotlib inline
import os
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd

import mfsmc_jax
from mfsmc_jax import plotting as plots
from mfsmc_jax.analysis.stability import rms_population, stable_wilson
from mfsmc_jax.engine import flights, results, sweep
from mfsmc_jax.runtime import enable_compilation_cache


def repo_root() -> Path:
    """The checkout holding sweeps/ (from the working directory up, else beside the package)."""
    for d in (Path.cwd(), *Path.cwd().parents):
        if (d / "sweeps" / "quick.toml").is_file():
            return d
    return Path(mfsmc_jax.__file__).resolve().parents[1]


ROOT = repo_root()
SMALL = os.environ.get("MFSMC_NOTEBOOK_SMALL") == "1"
RESULTS = Path(os.environ.get("MFSMC_RESULTS", ROOT / "out" / "quick"))
OUT = Path(os.environ.get("MFSMC_NOTEBOOK_OUT", ROOT / "out" / "notebooks"))
OUT = OUT / ("exploration-small" if SMALL else "exploration")
enable_compilation_cache()

# %% [markdown]
# ## Load, or run a small version of the sweep

# %%
if not (RESULTS / "results.parquet").is_file():
    raw = tomllib.loads((ROOT / "sweeps" / "quick.toml").read_text())
    raw["scenario"]["duration"] = 1.0 if SMALL else 6.0
    raw["sweep"]["seeds"] = 2 if SMALL else 4
    if SMALL:
        raw["sweep"]["controllers"] = ["pid", "mfsmc_state"]
        raw["sweep"]["grid"] = {"delay.input": [0.0, 0.006], "sensors.noise_scale": [1.0, 4.0]}
        raw["sweep"]["chunk_size"] = 8
    RESULTS = OUT / "results"
    print(f"no results found: running a small version of sweeps/quick.toml into {RESULTS}")
    sweep.run_sweep(sweep.sweep_from_table(raw), RESULTS, resume=True, progress=not SMALL)

table = results.load_results(RESULTS)
manifest = results.load_manifest(RESULTS)
laws = manifest["controllers"]
grid = list(manifest["config"]["sweep"].get("grid", {}))
print(
    f"{len(table)} flights of {', '.join(laws)}; grid axes {grid}; "
    f"{manifest['config']['scenario'].get('duration')} s flights on {manifest['device']}"
)

# %% [markdown]
# ## Counting by status
#
# `status` is the stability class of a flight: `unstable` (diverged: tilt or altitude error
# beyond the limits), `marginal` (bounded but oscillating at the end of the flight) or `stable`.

# %%
counts = table.groupby(["controller", "status"], sort=False).size().unstack(fill_value=0)
counts

# %% [markdown]
# ... and by one axis: the share of stable flights per input delay, per law, with its 95% Wilson
# interval and the group's class (`stable` when more than half its flights are stable, else the
# class more than half have, else `mixed`: the package's one rule, `analysis.stability`).

# %%
x, y = grid[0], grid[1] if len(grid) > 1 else "controller"
share = stable_wilson(table, ["controller", x])
share

# %% [markdown]
# ## Slicing
#
# Column names are dotted paths: in `DataFrame.query` quote them with backticks. Here: the
# flights at the paper's 3 ms delay (or the nearest grid value), median RMS errors per law and
# noise level over the flights that did not diverge (the package's RMS population: a diverged
# flight's RMS covers only the ticks before it diverged).

# %%
delays = np.sort(table[x].unique())
d0 = delays[np.argmin(np.abs(delays - 0.003))]
near = table.query(f"`{x}` == @d0")
pop = rms_population(near)
print(pop.label)
at = near[pop.mask]
at.pivot_table(index=y, columns="controller", values=["rms_z", "rms_phi"], aggfunc="median", sort=False)

# %% [markdown]
# ## Comparing laws flight by flight
#
# Flight `i` of every law flies the same grid point, the same sensor noise and the same random
# draws, so laws compare pairwise: the difference in RMS roll error on the same flight.

# %%
first, second = laws[0], laws[1] if len(laws) > 1 else laws[0]
keys = ["flight", "seed", *grid]
pair = table[table.controller == first].merge(
    table[table.controller == second], on=keys, suffixes=(f" {first}", f" {second}")
)
both = pair[~pair[f"diverged {first}"] & ~pair[f"diverged {second}"]]
diff = both[f"rms_phi {second}"] - both[f"rms_phi {first}"]
print(
    f"{len(both)} of {len(pair)} flights diverged under neither {first} nor {second} "
    f"({len(pair) - len(both)}, {(len(pair) - len(both)) / max(len(pair), 1):.0%}, left out); "
    f"{second} has the smaller RMS roll error in {(diff < 0).mean():.0%} of them "
    f"(median difference {diff.median():+.3g} rad)"
)
pd.crosstab(pair[f"status {first}"], pair[f"status {second}"])

# %% [markdown]
# ## Distributions of the flights that did not diverge
#
# The package's RMS population; the figure says how many flights were left out (diverged) for
# each law.

# %%
dist = plots.rms_distribution(table, "rms_phi", by="controller", kind="violin")
plots.save(dist, OUT / "figures" / "rms_phi_violin", ["png"])
dist.figure

# %%
dist = plots.rms_distribution(
    table[table.controller == second],
    "rms_z",
    by=y if y != "controller" else x,
    kind="ecdf",
    title=f"{second}: altitude error by {plots.label(y)}",
)
plots.save(dist, OUT / "figures" / "rms_z_ecdf", ["png"])
dist.figure

# %% [markdown]
# ## Looking at single flights
#
# Sweeps store no traces; `flights.trace_sweep_flights` re-simulates chosen flights from the
# manifest and `plots.flight_figure` draws true, estimated and desired z, phi, theta, psi. Here the flight with the largest RMS roll
# error of the second law, flown by every law (one law in small mode: each law compiles once).

# %%
worst = int(table[table.controller == second].sort_values("rms_phi").iloc[-1]["flight"])
chosen = [(second, worst)] if SMALL else [(law, worst) for law in laws]
series = plots.flight_figure(
    flights.trace_sweep_flights(RESULTS, chosen), title=f"re-simulated flights of {RESULTS.name}"
)
plots.save(series, OUT / "figures" / "worst_flight", ["png"])
series.figure
