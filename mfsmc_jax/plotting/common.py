"""What every results figure shares: labels with units, the columns a table offers, saving.

Figures of sweep results are built on matplotlib's object API with an Agg canvas: no pyplot, no
global backend change, the same output with or without a display. Every figure function returns a
:class:`Plot`: a small frozen dataclass holding the ``figure`` and the numbers it draws (one
subclass per kind of figure, e.g. :class:`~mfsmc_jax.plotting.maps.StabilityMap`), so a test or a
notebook reads what was drawn instead of its pixels. :func:`save` writes a :class:`Plot` or a bare
Figure.

Labels come from :data:`LABELS` and :func:`label` (name and unit, falling back to the column
name). A name that is not a column raises :class:`~mfsmc_jax.config.ConfigError` listing the
columns that would do.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import cast

import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from mfsmc_jax.analysis.stability import STATUSES
from mfsmc_jax.config import ConfigError
from mfsmc_jax.names import METRIC_FAMILY, METRIC_NAMES, metric_label

STATUS_COLOURS = {"stable": "#1a9850", "marginal": "#fdae61", "unstable": "#d73027"}

# One law's look among several: a law hidden exactly under another must still show, in colour
# and in grey (its own dash pattern and marker).
LINE_STYLES = ("-", "--", "-.", ":", (0, (5, 1, 1, 1, 1, 1)))
MARKERS = ("o", "s", "^", "D", "v")


def law_style(i: int, n: int) -> dict:
    """Line2D keywords of line ``i`` of ``n`` drawn over each other: colour ``Ci``, its own dash
    pattern and marker (markers staggered along the line), later lines thinner."""
    return {
        "color": f"C{i % 10}",
        "ls": LINE_STYLES[i % len(LINE_STYLES)],
        "marker": MARKERS[i % len(MARKERS)],
        "markevery": (0.02 * i, 0.1),
        "ms": 4,
        "lw": 1.8 - 0.9 * i / max(n - 1, 1),
    }


#: Axis label (name and unit) of a column: sweep axes by dotted path, metrics by field name.
LABELS: dict[str, str] = {
    "controller": "controller",
    "seed": "noise seed",
    "flight": "flight id",
    "delay.input": "input delay [s]",
    "sensors.noise_scale": "sensor noise [x datasheet sigma]",
    "sensors.gyro_bias_scale": "gyro bias [x 0.01 rad/s]",
    "sensors.gyro_bias_phi": "roll gyro bias [rad/s]",
    "sensors.gyro_bias_theta": "pitch gyro bias [rad/s]",
    "sensors.gyro_bias_psi": "yaw gyro bias [rad/s]",
    "sensors.gyro_sigma": "gyro noise sigma [rad/s]",
    "sensors.sonar_sigma": "ultrasonic noise sigma [m]",
    "sensors.gyro_rate": "gyro rate [Hz]",
    "sensors.sonar_rate": "ultrasonic rate [Hz]",
    "actuator.tau": "rotor lag time constant [s]",
    "plant.mass": "true mass [kg]",
    "plant.mass_scale": "true / nominal mass [-]",
    "plant.inertia_scale": "true / nominal inertia [-]",
    "plant.kt": "translational drag kt [kg/s]",
    "plant.kr": "rotational drag kr [N m s^2]",
    "plant.kt_axial": "axial drag kt_axial [kg/s]",
    "plant.kr_lin": "roll/pitch rate damping kr_lin [N m s]",
    "plant.t_max": "rotor thrust limit [N]",
    "model.tau": "modelled rotor lag [s]",
    "model.delay": "modelled input delay [s]",
    "model.uncertainty": "model uncertainty bound [-]",
    "model.mass": "nominal mass [kg]",
    "mfsmc.lam": r"sliding-surface slope $\lambda$ [1/s]",
    "mfsmc.sigma": r"MFSMC $\sigma$ [-]",
    "mfsmc.eta": r"MFSMC $\eta$",
    "smc.lam": r"SMC $\lambda$ [1/s]",
    "estimator.cf_tau": "complementary filter tau [s]",
    "estimator.alt_tau": "altitude low-pass tau [s]",
    **{name: metric_label(name) for name in METRIC_NAMES if METRIC_FAMILY[name].label},
}


def label(name: str) -> str:
    """Axis label of a column: :data:`LABELS`, else the name itself."""
    return LABELS.get(name, name)


# --------------------------------------------------------------------------------------------
# Columns


def axis_columns(table: pd.DataFrame) -> list[str]:
    """Columns that can serve as a map axis: controller, seed and the sweep axes."""
    metrics = set(METRIC_NAMES)
    return [c for c in table.columns if c not in metrics and c not in ("status", "diverged", "flight")]


def metric_columns(table: pd.DataFrame) -> list[str]:
    """Numeric metric columns of the table (the FlightMetrics fields it has, but ``diverged``)."""
    return [c for c in METRIC_NAMES if c in table.columns and c != "diverged"]


def require_column(table: pd.DataFrame, name: str, role: str, allowed: Sequence[str] | None = None) -> None:
    """Raise ConfigError unless ``name`` is a column (and one of ``allowed`` when given)."""
    choices = list(allowed) if allowed is not None else list(table.columns)
    if name not in table.columns or name not in choices:
        raise ConfigError(
            f"{role} {name!r}: not a column of the results table; allowed: {', '.join(choices) or '(none)'}"
        )


def require_controllers(table: pd.DataFrame, controllers: Iterable[str] | None) -> list[str]:
    """The controllers to show: ``controllers`` (one name or several) checked against the table's
    ``controller`` column, or all of them in table order when None; ConfigError for one absent."""
    present = list(pd.unique(cast(pd.Series, table["controller"]))) if "controller" in table.columns else []
    if controllers is None:
        return present
    names = [controllers] if isinstance(controllers, str) else list(controllers)
    for n in names:
        if n not in present:
            raise ConfigError(
                f"controller {n!r}: not in the results table; allowed: {', '.join(present) or '(none)'}"
            )
    return names


def check_statuses(statuses: Sequence[str]) -> None:
    """ConfigError unless every one of ``statuses`` is a stability class."""
    for s in statuses:
        if s not in STATUSES:
            raise ConfigError(f"statuses {s!r}: allowed: {', '.join(STATUSES)}")


@dataclasses.dataclass(frozen=True, eq=False)
class Plot:
    """A drawn figure; each kind of figure subclasses it with the numbers it draws.

    Attributes:
        figure: the matplotlib Figure, on an Agg canvas.
    """

    figure: Figure


def new_figure(n_panels: int, width: float = 4.2, height: float = 3.6) -> tuple[Figure, list]:
    """A figure of ``n_panels`` side by side sharing y, each ``width`` x ``height`` inches, on an
    Agg canvas with constrained layout; ``(figure, axes)``."""
    fig = Figure(figsize=(0.6 + width * n_panels, height), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, n_panels, sharey=True, squeeze=False)[0]
    return fig, list(axes)


def save(
    plot: Plot | Figure, path: str | Path, formats: Sequence[str] = ("png",), dpi: int = 150
) -> list[Path]:
    """Write ``plot`` (a :class:`Plot` or a Figure) as ``path`` with each suffix of ``formats``
    (``png``, ``pdf``, ``svg``...) at ``dpi`` dots per inch; returns the files written."""
    fig = plot.figure if isinstance(plot, Plot) else plot
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    out = []
    for fmt in formats:
        file = path.with_name(f"{path.name}.{fmt}")
        fig.savefig(file, dpi=dpi)
        out.append(file)
    return out
