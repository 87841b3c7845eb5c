"""The project's vocabulary: the controlled degrees of freedom, the input channels, their units
and labels. Every module that names a DOF or a channel takes it from here (no JAX, no NumPy).
"""

from __future__ import annotations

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


# Units of the per-flight metrics (mfsmc_jax.flight.metrics.FlightMetrics), by field-name prefix:
# "dof" means the unit of the field's DOF, "channel" that of its input channel.
_METRIC_UNITS = {
    "rms": "dof",
    "rms_est": "dof",
    "max": "dof",
    "final": "dof",
    "tail_std": "dof",
    "bl_width": "dof",
    "osc": "dof/s",
    "growth": "1/s",
    "t_limit": "s",
    "tail_frac": "-",
    "in_layer": "-",
    "effort": "channel",
    "chatter": "channel/s",
}
_SCALAR_UNITS = {"sat_frac": "-", "t_fail": "s", "diverged": ""}


def metric_unit(name: str) -> str:
    """The unit of a metric column (``rms_phi`` -> ``rad``, ``chatter_U1`` -> ``N/s``); '' if unknown."""
    if name in _SCALAR_UNITS:
        return _SCALAR_UNITS[name]
    prefix, _, last = name.rpartition("_")
    kind = _METRIC_UNITS.get(prefix)
    if kind is None:
        return ""
    if kind.startswith("dof"):
        return kind.replace("dof", DOF_UNIT[last]) if last in DOF_UNIT else ""
    if kind.startswith("channel"):
        return kind.replace("channel", CHANNEL_UNIT[last]) if last in CHANNEL_UNIT else ""
    return kind
