"""Time-series figures of flights, in the manner of the paper's Fig. 1.

Figures are built on matplotlib's object API with an Agg canvas (no pyplot, no global backend
change), so they render the same with or without a display.
"""

from __future__ import annotations

from collections.abc import Mapping

import matplotlib
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from mfsmc_jax.names import DOF_TEX, DOF_UNIT, DOFS

# Trace column of each controlled DOF and its axis label.
DOF_LABELS = tuple((d, f"{DOF_TEX[d]} [{DOF_UNIT[d]}]") for d in DOFS)


def flight_figure(traces: Mapping[str, pd.DataFrame], title: str | None = None) -> Figure:
    """A 4 x 2 grid of z, phi, theta, psi against time for one or more labelled flights.

    Left column: the true states; right column: the estimates the controller sees (the
    state-estimation view, where e.g. a gyro bias shows as the estimate on target while the truth
    is off). Each flight has its own colour; the desired trajectory, taken from the first trace,
    is black dashed. Rows share their y scale, so true and estimated values compare directly.

    Args:
        traces: label (e.g. the controller name) -> trace table with the columns of
            :func:`mfsmc_jax.closed_loop.trace_columns`: ``t`` [s], ``z``, ``phi``, ``theta``,
            ``psi``, their ``_est`` and ``_ref`` columns.
        title: optional figure title.
    """
    if not traces:
        raise ValueError("flight_figure needs at least one trace")
    fig = Figure(figsize=(11.0, 9.0), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(4, 2, sharex=True, sharey="row")
    colours = matplotlib.rcParams["axes.prop_cycle"].by_key()["color"]
    desired = next(iter(traces.values()))
    for row, (dof, label) in enumerate(DOF_LABELS):
        for col, suffix in enumerate(("", "_est")):
            ax = axes[row, col]
            for i, (name, trace) in enumerate(traces.items()):
                ax.plot(trace["t"], trace[dof + suffix], color=colours[i % len(colours)],
                        lw=1.2, label=name)  # fmt: skip
            ax.plot(desired["t"], desired[dof + "_ref"], "k--", lw=1.0, label="desired")
            ax.grid(alpha=0.3)
        axes[row, 0].set_ylabel(label)
    axes[0, 0].set_title("true state")
    axes[0, 1].set_title("estimated state (controller input)")
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    axes[0, 0].legend(loc="best", fontsize="small")
    if title:
        fig.suptitle(title)
    return fig
