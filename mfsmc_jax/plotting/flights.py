"""Time-series figures of flights, in the manner of the paper's Fig. 1.

Figures are built on matplotlib's object API with an Agg canvas (no pyplot, no global backend
change), so they render the same with or without a display. The traces are given, already flown:
a flight's ``trace`` (:func:`mfsmc_jax.engine.flights.run_flight`) or sweep flights re-flown with
one (:func:`mfsmc_jax.engine.flights.trace_sweep_flights`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import matplotlib
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from mfsmc_jax.names import DOF_TEX, DOF_UNIT, DOFS
from mfsmc_jax.plotting.common import LINE_STYLES, MARKERS, Plot, law_style  # noqa: F401 - its names

# Trace column of each controlled DOF and its axis label.
DOF_LABELS = tuple((d, f"{DOF_TEX[d]} [{DOF_UNIT[d]}]") for d in DOFS)


@dataclasses.dataclass(frozen=True, eq=False)
class FlightSeries(Plot):
    """What :func:`flight_figure` draws.

    Attributes:
        figure: the figure.
        traces: label -> trace table, as given, in the order drawn.
    """

    traces: dict[str, pd.DataFrame]


def flight_figure(traces: Mapping[str, pd.DataFrame], title: str | None = None) -> FlightSeries:
    """A 4 x 2 grid of z, phi, theta, psi against time for one or more labelled flights.

    Left column: the true states; right column: the estimates the controller sees (the
    state-estimation view, where e.g. a gyro bias shows as the estimate on target while the truth
    is off). Each flight has its own colour, dash pattern and marker; the desired trajectory,
    taken from the first trace, is black dashed. Rows share their y scale, so true and estimated
    values compare directly. Raises ValueError for no traces.

    Args:
        traces: label (e.g. the controller name) -> trace table with the columns of
            :func:`mfsmc_jax.flight.closed_loop.trace_columns`: ``t`` [s], ``z`` [m], ``phi``,
            ``theta``, ``psi`` [rad], their ``_est`` and ``_ref`` columns, one row per sample.
        title: optional figure title.
    """
    if not traces:
        raise ValueError("flight_figure needs at least one trace")
    fig = Figure(figsize=(11.0, 9.0), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(4, 2, sharex=True, sharey="row")
    colours = matplotlib.rcParams["axes.prop_cycle"].by_key()["color"]
    desired = next(iter(traces.values()))
    n = len(traces)
    for row, (dof, label) in enumerate(DOF_LABELS):
        for col, suffix in enumerate(("", "_est")):
            ax = axes[row, col]
            for i, (name, trace) in enumerate(traces.items()):
                # Laws that track alike draw on top of each other: each has its own dash pattern
                # and markers, and later ones are thinner, so every one stays visible.
                style = {**law_style(i, n), "color": colours[i % len(colours)]}
                ax.plot(trace["t"], trace[dof + suffix], label=name, **style)
            ax.plot(desired["t"], desired[dof + "_ref"], "k--", lw=1.0, label="desired")
            ax.grid(alpha=0.3)
        axes[row, 0].set_ylabel(label)
    axes[0, 0].set_title("true state")
    axes[0, 1].set_title("estimated state (controller input)")
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(
        handles, labels, loc="outside lower center", ncols=min(len(labels), 6), fontsize="small"
    )  # off the data
    if title:
        fig.suptitle(title)
    return FlightSeries(fig, dict(traces))
