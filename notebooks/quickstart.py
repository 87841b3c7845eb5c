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
# # Quickstart: a Monte Carlo sweep, its results table, a stability heat map
#
# Fly PID and the state-based model-free sliding mode law (MFSMC) over a small grid of input
# delay x sensor noise, several noise seeds per grid point, load the table of per-flight
# results and draw the fraction of seeds that stayed stable.
#
# The same from the command line:
#
#     mfsmc-jax sweep sweeps/quick.toml --out out/quick
#     mfsmc-jax plot out/quick
#
# This file is a [jupytext](https://jupytext.readthedocs.io) percent-format notebook: open it in
# Jupyter with `pip install -e '.[notebooks]'` (it opens as a notebook), or run it as a script.
# `MFSMC_NOTEBOOK_SMALL=1` shrinks it to a few short flights (the test suite does that);
# `MFSMC_NOTEBOOK_OUT` sets where it writes (default `out/notebooks` in the repository).

# %%
# %matplotlib inline
import os
from pathlib import Path

import mfsmc_jax
from mfsmc_jax import plotting as plots
from mfsmc_jax.engine import results, sweep
from mfsmc_jax.runtime import enable_compilation_cache


def repo_root() -> Path:
    """The checkout holding sweeps/ (from the working directory up, else beside the package)."""
    for d in (Path.cwd(), *Path.cwd().parents):
        if (d / "sweeps" / "quick.toml").is_file():
            return d
    return Path(mfsmc_jax.__file__).resolve().parents[1]


SMALL = os.environ.get("MFSMC_NOTEBOOK_SMALL") == "1"
OUT = Path(os.environ.get("MFSMC_NOTEBOOK_OUT", repo_root() / "out" / "notebooks"))
OUT = OUT / ("quickstart-small" if SMALL else "quickstart")
enable_compilation_cache()  # as the CLI: a second run does not recompile ($MFSMC_JAX_CACHE)
print(f"small mode: {SMALL}; writing to {OUT}")

# %% [markdown]
# ## The sweep
#
# A sweep config is what a TOML file in `sweeps/` holds, here as a dict: `[scenario]` keys change
# the flight (any scenario key), `[sweep]` says which laws, how many noise seeds per grid point,
# and the grid axes by dotted parameter path. `sweep_from_table` validates it (a mistake raises
# `ConfigError` naming the key, the value and what is allowed).

# %%
config = {
    "scenario": {"duration": 1.0 if SMALL else 6.0},
    "sweep": {
        "controllers": ["pid"] if SMALL else ["pid", "mfsmc_state"],
        "seeds": 2 if SMALL else 6,
        "seed": 0,
        "chunk_size": 8 if SMALL else 96,
        "grid": {
            "delay.input": [0.0, 0.006] if SMALL else [0.0, 0.003, 0.006, 0.01],
            "sensors.noise_scale": [1.0, 4.0] if SMALL else [0.0, 1.0, 2.0, 4.0],
        },
    },
}
sw = sweep.sweep_from_table(config)
print(sweep.dry_run_summary(sw, sw.chunk_size, n_devices=1))

# %% [markdown]
# `run_sweep` writes each chunk of flights as it finishes; with `resume=True` a rerun keeps what
# is on disk, so running this notebook again costs nothing.

# %%
table = sweep.run_sweep(sw, OUT, resume=True, progress=not SMALL)
print(f"{len(table)} flights")

# %% [markdown]
# ## The results table
#
# One row per flight: the controller, the flight id and seed, one column per sweep axis, the
# stability class (`stable`, `marginal`, `unstable`), the time of divergence and the metrics,
# e.g. the RMS of the true tracking errors `rms_z`, `rms_phi`, `rms_theta`, `rms_psi`.

# %%
table = results.load_results(OUT)
manifest = results.load_manifest(OUT)
print(manifest["controllers"], manifest["axes"], manifest["device"])
columns = ["controller", "flight", "seed", "delay.input", "sensors.noise_scale", "status", "rms_phi"]
table[columns].head()

# %%
sweep.summary(table)  # medians over the flights that did not diverge: column "RMS over"

# %% [markdown]
# ## Heat maps
#
# The fraction of seeds that stayed stable per grid point, one panel per law; the white line is
# the 50 % boundary, hatching marks cells where more than half of the flights are marginal or
# unstable, or no class has more than half (mixed). `sm.fractions` holds the numbers drawn (law ->
# fraction per cell), `sm.lo` and `sm.hi` their 95% Wilson intervals, `sm.dominant` each cell's
# class, `sm.figure` the figure.

# %%
sm = plots.stability_map(table, "delay.input", "sensors.noise_scale")
plots.save(sm, OUT / "figures" / "stability", ["png"])
print(sm.fractions[sw.controllers[0]])
sm.figure

# %% [markdown]
# The median RMS roll error over the seeds of each cell that did not diverge:

# %%
rm = plots.rms_map(table, "delay.input", "sensors.noise_scale", metric="rms_phi", stat="median")
plots.save(rm, OUT / "figures" / "rms_phi_median", ["png"])
rm.figure
