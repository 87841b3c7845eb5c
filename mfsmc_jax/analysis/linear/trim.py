"""The hover trim: its parameters, the start of the search, and Newton steps on the host.

The trim hovers at ``trajectory.z.base`` with zero attitude and offsets, no noise and no gyro
biases; it starts from :func:`~mfsmc_jax.flight.closed_loop.initial_carry` with the leaves a law
tags ``first_step`` taken after one step of the law (the sliding laws' boundary layers at their
equilibrium widths), and where that is not a fixed point of the period map ``F`` takes
``x <- x - (J_cc - I)^+ (F(x) - x)_c`` per channel block c (``docs/model.md`` §7).
"""

from __future__ import annotations

from typing import cast

import jax
import jax.numpy as jnp
import numpy as np

from mfsmc_jax import controllers
from mfsmc_jax.analysis.linear.state import Layout, with_first_step
from mfsmc_jax.controllers.common import ControlInputs
from mfsmc_jax.flight import closed_loop, estimator
from mfsmc_jax.flight.trajectory import reference
from mfsmc_jax.params import InitialOffsets, Params, SimConfig, hover_trajectory

NEWTON_STEPS = 3  # at most, on the host (the first is exact to round-off)
TRIM_TOL = 1e-11  # max |F(x) - x| below which the state counts as trimmed


def trim_params(p: Params) -> Params:
    """Hover at ``trajectory.z.base``, zero attitude and offsets, no noise, no gyro bias."""
    # Params leaves are annotated float; here they are arrays (traced, or one leaf of a batch).
    z0 = cast(float, jnp.asarray(p.trajectory.z.base))
    zero = cast(float, jnp.zeros_like(z0))
    s = p.sensors._replace(noise_scale=zero, gyro_bias_phi=zero, gyro_bias_theta=zero, gyro_bias_psi=zero)
    return p._replace(trajectory=hover_trajectory(z0), initial=InitialOffsets(*(zero,) * 8), sensors=s)


def start_carry(pt: Params, config: SimConfig, lay: Layout) -> closed_loop.Carry:
    """The initial carry with the law's ``first_step`` leaves from one step of the law at the
    initial (trim) estimate, as the first tick of a flight sets them (no scan: that would
    compile the tick once more)."""
    c0 = closed_loop.initial_carry(pt, config)
    if not any(e.tag.first_step for e in lay.entries):
        return c0
    est, _ = estimator.step(c0.est, c0.held, pt, config)
    _, st = controllers.get(config.controller).step(
        c0.ctrl, ControlInputs(est, reference(pt.trajectory, 0.0)), pt, config
    )
    return cast(closed_loop.Carry, with_first_step(c0, c0._replace(ctrl=st), lay))


def solve_trim(fn, lay: Layout, pb: Params, nb: int) -> dict:
    """Evaluate the kernel ``fn(params, x, use_x)`` at the start of the trim and take Newton
    steps on the host.

    ``x <- x - (J_cc - I)^+ r_c`` per channel block c (the channels decouple at hover, so this
    is Newton's step; ``lstsq`` handles exactly neutral, frozen coordinates). Off-trim
    coordinates (altitude, thrust and the controllers' states that hold it) enter the map
    affinely, so one step lands on the trim to round-off; a flight already at its trim takes
    none. Returns the kernel's output at the last state.
    """
    x = np.zeros((nb, lay.size))
    use = np.zeros(nb, bool)
    out = jax.device_get(fn(pb, x, use))
    for _ in range(NEWTON_STEPS):
        r = np.asarray(out["r"])
        need = np.max(np.abs(r), axis=1) > TRIM_TOL
        if not need.any():
            break
        blocks = [np.asarray(b) for b in out["blocks"]]
        x = np.array(out["x"])
        for b in np.nonzero(need)[0]:
            for c, s in enumerate(lay.slices):
                rc = r[b, s]
                if np.max(np.abs(rc)) > TRIM_TOL:
                    A = blocks[c][b] - np.eye(s.stop - s.start)
                    x[b, s] -= np.linalg.lstsq(A, rc, rcond=None)[0]
        use = use | need
        out = jax.device_get(fn(pb, x, use))
    return out
