"""The analysis' result columns per flight, and its public entry points :func:`analyse` and
:func:`modes`.

Columns, each a float64 array (batch,):

``lin_growth``      [1/s] dominant growth rate of the loop over all channels (the max); > 0 means
                    the hover is linearly unstable (altitude part: the stand-in's);
``lin_freq``        [Hz] the frequency of that mode (0 for a real eigenvalue);
``lin_radius``      spectral radius of the whole monodromy (stand-in for the differentiator),
                    less the frozen coordinates;
``lin_growth_att``, ``lin_freq_att``  the dominant mode of the attitude channels (roll, pitch,
                    yaw): exact;
``lin_growth_z``, ``lin_freq_z``      the altitude channel's dominant mode with the
                    describing-function stand-in of the differentiator;
``lin_coupling``    largest cross-channel Jacobian entry / largest entry (decoupling check);
``lin_residual``    max |change of the linear state over one period| at the trim (trim check,
                    stand-in map).
"""

from __future__ import annotations

import numpy as np

from mfsmc_jax.analysis.linear.jacobian import Linearisation, linearise
from mfsmc_jax.analysis.linear.modes import ChannelModes, dominant
from mfsmc_jax.params import Params, SimConfig

COLUMNS = (
    "lin_growth",
    "lin_freq",
    "lin_radius",
    "lin_growth_att",
    "lin_freq_att",
    "lin_growth_z",
    "lin_freq_z",
    "lin_coupling",
    "lin_residual",
)


def columns(lin: Linearisation) -> dict[str, np.ndarray]:
    """The columns of :func:`analyse` from a :class:`Linearisation` (arrays of shape (batch,))."""
    pdt = lin.period * lin.dt
    nb = lin.residual.shape[0]
    cols = {k: np.full(nb, np.nan) for k in COLUMNS}
    for b in range(nb):
        dom, radius = [], 0.0
        for m in lin.modes(b):
            dom.append(dominant(m.loop, pdt))
            for mu in (m.loop, m.rest):
                if mu.size:
                    radius = max(radius, float(np.max(np.abs(mu))))
        g_att = max(dom[1:], key=lambda t: t[0])
        g_all = max(dom, key=lambda t: t[0])
        cols["lin_growth"][b], cols["lin_freq"][b] = g_all[0], g_all[1]
        cols["lin_growth_att"][b], cols["lin_freq_att"][b] = g_att[0], g_att[1]
        cols["lin_growth_z"][b], cols["lin_freq_z"][b] = dom[0][0], dom[0][1]
        cols["lin_radius"][b] = radius
    cols["lin_coupling"] = lin.coupling.copy()
    cols["lin_residual"] = lin.residual.copy()
    return cols


def analyse(params: Params, config: SimConfig, *, batched: bool = True) -> dict[str, np.ndarray]:
    """Linear stability of the hover for each flight of a batch (module docstring: the columns).

    Args:
        params: a Params tree whose leaves have a leading batch axis (as the sweep builds them),
            or one flight's scalar params with ``batched=False``.
        config: the static settings; ``config.controller`` must not be ``"hosm"`` (ValueError).

    Returns:
        ``{column: float64 array (batch,)}`` in the order of :data:`COLUMNS` (0-d arrays with
        ``batched=False``).

    One jitted kernel per (config, sensor period, actuator-model rows), vmapped over the batch
    like flights; compiled functions are cached. Float64 inside ``jax.enable_x64`` only; the
    eigenvalues on the host.
    """
    cols = columns(linearise(params, config, batched=batched))
    if not batched:
        cols = {k: v[0] for k, v in cols.items()}
    return cols


def modes(params: Params, config: SimConfig) -> list[ChannelModes]:
    """One flight's (scalar params) :class:`ChannelModes` of z, phi, theta, psi, for inspection."""
    return linearise(params, config, batched=False).modes(0)
