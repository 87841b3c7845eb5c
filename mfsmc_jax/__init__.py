"""mfsmc_jax: Monte Carlo robustness analysis of quadrotor flight controllers in JAX.

The public names a user needs; the modules hold the details (plant, sensors, estimator,
controllers, closed_loop, metrics).
"""

from mfsmc_jax.closed_loop import FlightResult, simulate, simulate_batch, simulate_jit, trace_columns
from mfsmc_jax.metrics import FlightMetrics
from mfsmc_jax.params import (
    Params,
    SimConfig,
    default_params,
    get_path,
    hover_trajectory,
    ideal_conditions,
    pid_design,
    replace_path,
)

__version__ = "0.1.0"

__all__ = [
    "FlightMetrics",
    "FlightResult",
    "Params",
    "SimConfig",
    "default_params",
    "get_path",
    "hover_trajectory",
    "ideal_conditions",
    "pid_design",
    "replace_path",
    "simulate",
    "simulate_batch",
    "simulate_jit",
    "trace_columns",
    "__version__",
]
