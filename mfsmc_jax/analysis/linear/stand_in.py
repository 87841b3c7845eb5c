"""The differentiator's linear stand-in: Levant's signed powers by their describing functions.

Each ``|e|^p sign e`` of :func:`~mfsmc_jax.flight.estimator.smd_step` (p < 1: infinite slope at
the trim's zero error) becomes ``N_p(A_i) e``, its first-harmonic gain at the amplitude ``A_i`` of
its own error under the sonar noise (``docs/model.md`` §7).
"""

from __future__ import annotations

import math

import jax.numpy as jnp

from mfsmc_jax.flight import estimator
from mfsmc_jax.flight.estimator import LEVANT_GAINS
from mfsmc_jax.params import Params

SONAR_AMPLITUDE_FLOOR = 1e-4  # m, A_0 of the stand-in for noise-free scenarios


def df_gain(p: float, amplitude):
    """Describing-function gain of ``|e|^p sign e`` at amplitude A (first harmonic / A).

    ``N_p(A) = (2/pi) A^(p-1) sqrt(pi) Gamma((p+2)/2) / Gamma((p+3)/2)``; ``N_0 = 4/(pi A)``.
    """
    c = (2.0 / math.pi) * math.sqrt(math.pi) * math.gamma((p + 2) / 2) / math.gamma((p + 3) / 2)
    return c * amplitude ** (p - 1.0)


def df_amplitudes(order: int, L, a0) -> tuple:
    """Error amplitudes ``A_0..A_n`` of the differentiator's levels (``docs/model.md`` §7).

    ``A_i = lam_{n-i+1} L^(1/(n-i+2)) A_{i-1}^(p_{i-1})``, ``p_j = (n-j)/(n-j+1)``: the error of
    level i is minus the correction of level i-1.
    """
    n = order
    amps = [a0]
    for i in range(1, n + 1):
        lam = LEVANT_GAINS[n - i + 1]
        p_prev = (n - i + 1) / (n - i + 2)
        amps.append(lam * L ** (1.0 / (n - i + 2)) * amps[-1] ** p_prev)
    return tuple(amps)


def recursive_smd_step(z: tuple, f, L, dt: float, signed_power) -> tuple:
    """:func:`~mfsmc_jax.flight.estimator.smd_step` with level i's ``|e|^p sign e`` replaced by
    ``signed_power(e, p, i)`` (p = 0 for the last level's sign)."""
    return estimator.smd_step(z, f, L, dt, signed_power)


def describing_function_step(amplitudes: tuple):
    """The linear stand-in differentiator ``differentiator(z, f, L, dt) -> z`` for
    :func:`~mfsmc_jax.flight.closed_loop.make_tick`: level i's ``|e|^p sign e`` becomes
    ``N_p(A_i) e`` (:func:`df_gain`, :func:`df_amplitudes`)."""

    def step(z, f, L, dt):
        return recursive_smd_step(z, f, L, dt, lambda e, p, i: df_gain(p, amplitudes[i]) * e)

    return step


def stand_in(p: Params, order: int):
    """The stand-in differentiator of one flight: ``A_0 = max(sonar_sigma * noise_scale, floor)``
    (the scenario's noise, before the trim turns it off)."""
    a0 = jnp.maximum(p.sensors.sonar_sigma * p.sensors.noise_scale, SONAR_AMPLITUDE_FLOOR)
    return describing_function_step(df_amplitudes(order, p.estimator.smd_L, a0))
