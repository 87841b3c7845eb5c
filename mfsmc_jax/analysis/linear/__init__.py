"""The loop's own linear stability: the Jacobian of one sensor period of the closed-loop tick
about hover, its modes per channel, and the ``lin_*`` columns (:func:`analyse`).

Modules, bottom to top: :mod:`.state` (which carry leaves are coordinates, by their paths and
the laws' tags), :mod:`.period` (the sensor period), :mod:`.stand_in` (the differentiator's
describing-function stand-in), :mod:`.trim`, :mod:`.modes` (eigenvalues per channel block),
:mod:`.jacobian` (the kernel: trim and Jacobian), :mod:`.columns` (the results). The method and
its limits: ``docs/model.md`` §7.
"""

from __future__ import annotations

from mfsmc_jax.analysis.linear.columns import COLUMNS, analyse, columns, modes
from mfsmc_jax.analysis.linear.jacobian import (
    COMPILER_OPTIONS,
    Linearisation,
    Monodromy,
    linearise,
    monodromy,
)
from mfsmc_jax.analysis.linear.modes import ChannelModes, channel_modes, growth_of
from mfsmc_jax.analysis.linear.period import MAX_PERIOD, sensor_period
from mfsmc_jax.analysis.linear.stand_in import (
    SONAR_AMPLITUDE_FLOOR,
    describing_function_step,
    df_amplitudes,
    df_gain,
    recursive_smd_step,
)
from mfsmc_jax.analysis.linear.state import (
    CHANNELS,
    SUPPORTED,
    Layout,
    Piece,
    flatten,
    from_canonical,
    layout,
    to_canonical,
    unflatten,
)
from mfsmc_jax.analysis.linear.trim import NEWTON_STEPS, TRIM_TOL, trim_params

__all__ = [
    "CHANNELS",
    "COLUMNS",
    "COMPILER_OPTIONS",
    "MAX_PERIOD",
    "NEWTON_STEPS",
    "SONAR_AMPLITUDE_FLOOR",
    "SUPPORTED",
    "TRIM_TOL",
    "ChannelModes",
    "Layout",
    "Linearisation",
    "Monodromy",
    "Piece",
    "analyse",
    "channel_modes",
    "columns",
    "describing_function_step",
    "df_amplitudes",
    "df_gain",
    "flatten",
    "from_canonical",
    "growth_of",
    "layout",
    "linearise",
    "modes",
    "monodromy",
    "recursive_smd_step",
    "sensor_period",
    "to_canonical",
    "trim_params",
    "unflatten",
]
