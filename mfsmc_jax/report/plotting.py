"""The canvas of the report's figures: PNGs at 150 dpi, fonts of 8 pt or more, matplotlib's object API with an Agg canvas (no
pyplot, no global backend change). Each claim module draws its own figure on it, from what its
evaluator computed (:attr:`mfsmc_jax.report.claim.ClaimResult.data`)."""

from __future__ import annotations

from pathlib import Path

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

DPI = 150  # dots per inch of every report PNG (80 made 336 x 272 px figures with unreadable fonts)


def new_figure(w: float, h: float) -> Figure:
    """An empty figure of ``w`` x ``h`` inches with constrained layout, on an Agg canvas."""
    fig = Figure(figsize=(w, h), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def save(fig: Figure, folder: Path, name: str) -> Path:
    """Write ``fig`` as ``folder/<name>.png`` at :data:`DPI`; its path."""
    path = folder / f"{name}.png"
    fig.savefig(path, dpi=DPI)
    return path
