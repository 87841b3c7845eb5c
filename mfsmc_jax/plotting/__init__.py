"""Figures, one module per kind; every figure is a matplotlib Figure on an Agg canvas.

* :mod:`.common`: labels with units, the columns a table offers, :class:`Plot`, saving;
* :mod:`.maps`: stability and RMS heat maps over two axes (with the linear boundary);
* :mod:`.distributions`: violins and ECDFs of a metric, the share of each stability class;
* :mod:`.flights`: time series of flights (the paper's Fig. 1 layout);
* :mod:`.margin`: margin-search figures;
* :mod:`.tune`: the convergence of a tuning run;
* :mod:`.sensitivity`: the Sobol' index bars of a sensitivity run.

Plotting takes data (tables, traces) and imports no engine. Each figure function returns a
:class:`Plot` subclass holding the ``figure`` and the numbers it draws; :func:`save` writes
either. The functions a user calls are re-exported here: ``from mfsmc_jax import plotting``,
then ``sm = plotting.stability_map(table, "delay.input", "mfsmc.lam")`` and
``sm.fractions["pid"]``.
"""

from mfsmc_jax.plotting.common import (
    LABELS,
    Plot,
    axis_columns,
    label,
    metric_columns,
    require_column,
    save,
)
from mfsmc_jax.plotting.distributions import RmsDistribution, StatusBars, rms_distribution, status_bars
from mfsmc_jax.plotting.flights import FlightSeries, flight_figure
from mfsmc_jax.plotting.maps import (
    P95_MIN_FLIGHTS,
    RmsMap,
    StabilityMap,
    cell_counts,
    cell_statistic,
    dominant_status,
    rms_map,
    stability_fraction,
    stability_map,
)
from mfsmc_jax.plotting.margin import MarginPlot, margin_figure
from mfsmc_jax.plotting.sensitivity import SobolBars, sobol_bars
from mfsmc_jax.plotting.tune import ConvergencePlot, convergence_figure

__all__ = [
    "LABELS",
    "P95_MIN_FLIGHTS",
    "ConvergencePlot",
    "FlightSeries",
    "MarginPlot",
    "Plot",
    "RmsDistribution",
    "RmsMap",
    "SobolBars",
    "StabilityMap",
    "StatusBars",
    "axis_columns",
    "cell_counts",
    "cell_statistic",
    "convergence_figure",
    "dominant_status",
    "flight_figure",
    "label",
    "margin_figure",
    "metric_columns",
    "require_column",
    "rms_distribution",
    "rms_map",
    "save",
    "sobol_bars",
    "stability_fraction",
    "stability_map",
    "status_bars",
]
