"""mfsmc_jax: Monte Carlo robustness analysis of quadrotor flight controllers in JAX.

The public names a user needs; the packages hold the details: ``flight`` (plant, sensors,
estimator, trajectory, metrics, closed loop), ``controllers``, ``config`` (every check of a config),
``engine`` (batches, sweeps, margin search, results on disk), ``analysis`` (stability classes,
linear analysis), ``plotting`` and ``report``. Names are imported on first use, so that
``import mfsmc_jax`` (and the CLI's ``--help``) does not start JAX.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.4.0"

_EXPORTS = {
    "FlightResult": "mfsmc_jax.flight.closed_loop",
    "simulate": "mfsmc_jax.flight.closed_loop",
    "simulate_batch": "mfsmc_jax.flight.closed_loop",
    "simulate_jit": "mfsmc_jax.flight.closed_loop",
    "trace_columns": "mfsmc_jax.flight.closed_loop",
    "FlightMetrics": "mfsmc_jax.flight.metrics",
    "Params": "mfsmc_jax.params",
    "SimConfig": "mfsmc_jax.params",
    "default_params": "mfsmc_jax.params",
    "get_path": "mfsmc_jax.params",
    "hover_trajectory": "mfsmc_jax.params",
    "ideal_conditions": "mfsmc_jax.params",
    "loop_shaped_pid": "mfsmc_jax.controllers.pid_design",
    "pole_placement_pid": "mfsmc_jax.controllers.pid_design",
    "replace_path": "mfsmc_jax.params",
    "load_scenario": "mfsmc_jax.config",
    "load_sweep": "mfsmc_jax.config.sweep",
    "run_sweep": "mfsmc_jax.engine.sweep",
    "load_results": "mfsmc_jax.engine.results",
    "load_manifest": "mfsmc_jax.engine.results",
}

__all__ = sorted(_EXPORTS) + ["__version__"]


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'mfsmc_jax' has no attribute {name!r}")


def __dir__() -> list[str]:
    return __all__
