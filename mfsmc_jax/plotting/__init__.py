"""Figures, one module per kind; every figure is a matplotlib Figure on an Agg canvas.

* :mod:`.common`: labels with units, the columns a table offers, saving;
* :mod:`.maps`: stability and RMS heat maps over two axes (with the linear boundary);
* :mod:`.distributions`: violins and ECDFs of a metric, the share of each stability class;
* :mod:`.flights`: time series of flights (the paper's Fig. 1 layout), re-flown sweep flights;
* :mod:`.margin`: margin-search figures;
* :mod:`.page`: one HTML page per results folder (JAX-free).

The functions a user calls are re-exported here: ``from mfsmc_jax import plotting``, then
``plotting.stability_map(table, "delay.input", "mfsmc.lam")``.
"""

from mfsmc_jax.plotting.common import LABELS, axis_columns, label, metric_columns, require_column, save
from mfsmc_jax.plotting.distributions import rms_distribution, status_bars
from mfsmc_jax.plotting.flights import flight_figure, time_series
from mfsmc_jax.plotting.maps import (
    P95_MIN_FLIGHTS,
    cell_counts,
    cell_statistic,
    dominant_status,
    rms_map,
    stability_fraction,
    stability_map,
)
from mfsmc_jax.plotting.margin import margin_figure

__all__ = [
    "LABELS",
    "P95_MIN_FLIGHTS",
    "cell_counts",
    "axis_columns",
    "cell_statistic",
    "dominant_status",
    "flight_figure",
    "label",
    "margin_figure",
    "metric_columns",
    "require_column",
    "rms_distribution",
    "rms_map",
    "save",
    "stability_fraction",
    "stability_map",
    "status_bars",
    "time_series",
]
