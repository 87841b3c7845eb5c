"""The sensor period: the number of control ticks after which every sensor's sampling repeats."""

from __future__ import annotations

import math
from fractions import Fraction

import jax.numpy as jnp
import numpy as np

from mfsmc_jax.flight import sensors

MAX_PERIOD = 400  # ticks: a longer sensor period is refused


def _exact(value: float) -> Fraction:
    """The decimal the number was written as: the shortest float32 repr (sweeps store float32)."""
    v = float(value)
    if not math.isfinite(v) or v <= 0:
        raise ValueError(f"sensor or control rate must be finite and > 0, got {v}")
    return Fraction(str(np.float32(v))) if float(np.float32(v)) == v else Fraction(repr(v))


def sensor_period(rates, control_rate: float, max_period: int = MAX_PERIOD) -> int:
    """Smallest number of control ticks after which every sensor's sampling pattern repeats.

    A sensor of rate r samples where ``floor(k r / f_c)`` increases (:func:`sensors.samples_at`);
    with ``r / f_c = p / q`` in lowest terms that pattern has period q (1 when ``r >= f_c``:
    every tick). The period of all of them is the lcm. Rates are taken as the decimals they
    were written as (a float32 ``33.3`` is 333/10). Raises ValueError above ``max_period``.
    """
    fc = _exact(control_rate)
    period = 1
    for r in rates:
        ratio = _exact(r) / fc
        q = 1 if ratio >= 1 else ratio.denominator
        period = period * q // math.gcd(period, q)
        if period > max_period:
            raise ValueError(
                f"the sensor sampling patterns repeat only every {period}+ control ticks "
                f"(rates {sorted({float(x) for x in rates})} Hz at {float(control_rate)} Hz); "
                f"the linear analysis needs a period of at most {max_period} ticks"
            )
    return period


def check_period(rates, control_rate: float, period: int) -> None:
    """The simulator's own ``samples_at`` (float32) repeats with ``period`` from tick P on."""
    k = jnp.arange(period, 3 * period)
    for r in rates:
        due = np.asarray(sensors.samples_at(k, jnp.float32(r), control_rate))
        if not np.array_equal(due[:period], due[period:]):
            raise ValueError(
                f"sensor rate {r} Hz: the simulator's sampling pattern does not repeat every "
                f"{period} ticks (float round-off in samples_at); cannot linearise one period"
            )
