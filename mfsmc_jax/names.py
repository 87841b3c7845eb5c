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

CHANNEL_NAME = {"U1": "thrust U1", "U2": "roll torque U2", "U3": "pitch torque U3",
                "U4": "yaw torque U4"}  # fmt: skip
CHANNEL_UNIT = {"U1": "N", "U2": "N m", "U3": "N m", "U4": "N m"}

# The 12 rigid-body states of the plant, in PlantState order.
STATE_NAMES = ("x", "y", "z", "phi", "theta", "psi", "xd", "yd", "zd", "phid", "thetad", "psid")
