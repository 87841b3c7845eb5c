"""The canvas of the report's figures: small PNGs, matplotlib's object API with an Agg canvas (no
pyplot, no global backend change). Each claim module draws its own figure on it, from what its
evaluator computed (:attr:`mfsmc_jax.report.claim.ClaimResult.data`)."""

from __future__ import annotations

from pathlib import Path

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

DPI = 80  # dots per inch of every report PNG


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
