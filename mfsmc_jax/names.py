"""The project's vocabulary: the controlled degrees of freedom, the input channels, the per-flight
metrics, their units and labels. Every module that names a DOF, a channel or a metric takes it
from here (no JAX, no NumPy).
"""

from __future__ import annotations

from typing import NamedTuple

DOFS = ("z", "phi", "theta", "psi")  # the controlled degrees of freedom, in this order everywhere
ANGLES = DOFS[1:]
CHANNELS = ("U1", "U2", "U3", "U4")  # thrust and the roll, pitch and yaw moments

DOF_NAME = {"z": "altitude", "phi": "roll", "theta": "pitch", "psi": "yaw"}
DOF_UNIT = {"z": "m", "phi": "rad", "theta": "rad", "psi": "rad"}
DOF_SYMBOL = {"z": "z", "phi": "φ", "theta": "θ", "psi": "ψ"}  # Unicode, for Markdown and text
DOF_TEX = {"z": "z", "phi": r"$\phi$", "theta": r"$\theta$", "psi": r"$\psi$"}  # for matplotlib

CHANNEL_NAME = {"U1": "thrust U1", "U2": "roll torque U2", "U3": "pitch torque U3", "U4": "yaw torque U4"}
CHANNEL_UNIT = {"U1": "N", "U2": "N m", "U3": "N m", "U4": "N m"}

# The 12 rigid-body states of the plant, in PlantState order.
STATE_NAMES = ("x", "y", "z", "phi", "theta", "psi", "xd", "yd", "zd", "phid", "thetad", "psid")


class MetricFamily(NamedTuple):
    """One family of per-flight metrics (:class:`mfsmc_jax.flight.metrics.FlightMetrics`): the
    fields ``<prefix>_<column>`` for each column of ``over``, or the one field ``prefix`` where
    ``over`` is empty. What each computes: :mod:`mfsmc_jax.flight.metrics`."""

    prefix: str
    over: tuple[str, ...]  # DOFS, CHANNELS, or () for one value per flight
    unit: str  # "{u}" stands for the column's unit (DOF_UNIT or CHANNEL_UNIT)
    group: str  # "error", "effort", "layer" or "stability"
    row: str  # its row label in the one-flight table (METRIC_TABLE_BLOCKS, METRIC_SCALAR_ROWS)
    label: str  # axis label: "{name}" the column's name, "{unit}" the field's unit; "" the field name


# The metric schema: every per-flight metric, in FlightMetrics order (the results tables' order).
METRIC_FAMILIES = (
    MetricFamily("rms", DOFS, "{u}", "error", "RMS error (true)", "RMS {name} error [{unit}]"),
    MetricFamily(
        "rms_est", DOFS, "{u}", "error", "RMS error (estimated)", "RMS estimated {name} error [{unit}]"
    ),
    MetricFamily(
        "rms_obs", DOFS, "{u}", "error", "RMS estimation error", "RMS {name} estimate - true [{unit}]"
    ),
    MetricFamily("max", DOFS, "{u}", "error", "max |error| (true)", "max |{name} error| [{unit}]"),
    MetricFamily("final", DOFS, "{u}", "error", "final error (true)", "final {name} error [{unit}]"),
    MetricFamily("effort", CHANNELS, "{u}", "effort", "RMS effort", "RMS effort, {name} [{unit}]"),
    MetricFamily("sat_frac", (), "-", "effort", "saturated fraction", "fraction of ticks saturated [{unit}]"),
    MetricFamily("chatter", CHANNELS, "{u}/s", "effort", "chattering [per s]", "chattering, {name} [{unit}]"),
    MetricFamily(
        "bl_width", DOFS, "{u}", "layer", "boundary layer (mean)", "{name} boundary-layer width (mean)"
    ),
    MetricFamily(
        "in_layer",
        DOFS,
        "-",
        "layer",
        "fraction in layer",
        "{name}: fraction of ticks in the boundary layer [{unit}]",
    ),
    MetricFamily("osc", DOFS, "{u}/s", "stability", "oscillation index", "{name} oscillation index [{unit}]"),
    MetricFamily("growth", DOFS, "1/s", "stability", "growth", ""),
    MetricFamily("growth_se", DOFS, "1/s", "stability", "growth_se", ""),
    MetricFamily("tail_std", DOFS, "{u}", "stability", "tail_std", ""),
    MetricFamily("t_limit", DOFS, "s", "stability", "t_limit", ""),
    MetricFamily("tail_frac", DOFS, "-", "stability", "tail_frac", ""),
    MetricFamily("diverged", (), "", "stability", "diverged", ""),
    MetricFamily("t_fail", (), "s", "stability", "t_fail [s]", "time of divergence [{unit}]"),
)

_COLUMN_UNIT = {**DOF_UNIT, **CHANNEL_UNIT}
_COLUMN_NAME = {**DOF_NAME, **CHANNEL_NAME}


def _fields(f: MetricFamily) -> tuple[str, ...]:
    return tuple(f"{f.prefix}_{c}" for c in f.over) if f.over else (f.prefix,)


METRIC_FAMILY = {name: f for f in METRIC_FAMILIES for name in _fields(f)}  # field name -> family
METRIC_NAMES = tuple(METRIC_FAMILY)  # the FlightMetrics fields, in order
METRIC_COLUMN = {name: c for f in METRIC_FAMILIES for name, c in zip(_fields(f), f.over)}  # DOF/channel
METRIC_UNITS = {
    name: f.unit.format(u=_COLUMN_UNIT.get(METRIC_COLUMN.get(name, ""), ""))
    for name, f in METRIC_FAMILY.items()
}

# The one-flight table (``mfsmc-jax simulate``): blocks ``(columns, header, {prefix: row label})``
# of the families over the block's columns, rows in this order; the single values follow.
METRIC_TABLE_BLOCKS: tuple[tuple[tuple[str, ...], tuple[str, ...], dict[str, str]], ...] = tuple(
    (columns, header, {p: next(f.row for f in METRIC_FAMILIES if f.prefix == p) for p in prefixes})
    for columns, header, prefixes in (
        (
            DOFS,
            tuple(f"{d} [{DOF_UNIT[d]}]" for d in DOFS),
            (
                "rms",
                "rms_est",
                "rms_obs",
                "max",
                "final",
                "growth",
                "growth_se",
                "tail_std",
                "t_limit",
                "tail_frac",
            ),
        ),
        (CHANNELS, tuple(f"{c} [{CHANNEL_UNIT[c]}]" for c in CHANNELS), ("effort", "chatter")),
        (DOFS, tuple(f"{d} [{DOF_UNIT[d]}]" for d in DOFS), ("osc", "bl_width", "in_layer")),
    )
)
METRIC_SCALAR_ROWS = {f.prefix: f.row for f in METRIC_FAMILIES if not f.over}  # name -> row label

_in_table = [p for _, _, rows in METRIC_TABLE_BLOCKS for p in rows]
assert sorted(_in_table) == sorted(f.prefix for f in METRIC_FAMILIES if f.over), "table != schema"
assert all(
    f.over == columns for columns, _, rows in METRIC_TABLE_BLOCKS for f in METRIC_FAMILIES if f.prefix in rows
), "a family in a block of other columns"


def metric_unit(name: str) -> str:
    """The unit of a metric column (``rms_phi`` -> ``rad``, ``chatter_U1`` -> ``N/s``); '' if unknown."""
    return METRIC_UNITS.get(name, "")


def metric_label(name: str) -> str:
    """The axis label of a metric column (``rms_phi`` -> ``RMS roll error [rad]``): its family's
    ``label`` with the column's name and the unit filled in; the name itself where the family has
    no label or ``name`` is no metric."""
    f = METRIC_FAMILY.get(name)
    if f is None or not f.label:
        return name
    return f.label.format(name=_COLUMN_NAME.get(METRIC_COLUMN.get(name, ""), ""), unit=METRIC_UNITS[name])
