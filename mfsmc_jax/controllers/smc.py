"""Conventional model-based SMC (paper Eq. 1, ``u = u_eq + u_cor``): the reference design that
the model-free laws give up.

Same sliding variable and boundary layer as the model-free laws (:mod:`.sliding`); the
equivalent control comes from the nominal model (Eqs. 15-16 with the nominal mass and inertias,
no drag, no actuator dynamics), ``x'' = f_nom(x_hat) + b u``::

    u_eq  = b_hat^-1 (-f_nom + xdd_d - lam xt')
    u_cor = -b_hat^-1 (K - phi') sat(S, phi)
    K     = |beta - 1| |f_nom - xdd_d + lam xt'| + beta sigma |f_nom| + beta eta

where ``sigma |f_nom|`` is the assumed bound on the model error ``|f - f_nom|``. This is the
state-based law of :mod:`.mfsmc` with ``f_hat`` replaced by the model.

Two consequences of the paper's boundary layer, measured in ``tests/test_controllers.py``:
inside the layer the correction is only ``lam S``, so even with an exact model the altitude
settles ``(1 - sqrt(1 - unc^2)) g / lam^2`` (0.2 m at the defaults) off its reference, because
``b_hat < b``; and outside the layer ``|S| - phi`` shrinks at about ``beta eta`` only, since the
switching gain ``lam phi`` grows with the layer while S shrinks.
"""

from __future__ import annotations

import jax.numpy as jnp

from mfsmc_jax.controllers.sliding import Channel, ChannelTerms, make_sliding_law
from mfsmc_jax.params import SlidingParams


def model_based_terms(ch: Channel, b_hat, beta, u_now, u_prev, f_nom, g: SlidingParams):
    del u_now, u_prev
    robust = beta * g.sigma * jnp.abs(f_nom) + beta * g.eta
    K = jnp.abs(beta - 1.0) * jnp.abs(f_nom - ch.xdd_d + g.lam * ch.xtd) + robust
    K_d = jnp.abs(beta - 1.0) * jnp.abs(f_nom - ch.xdd_d) + robust
    return ChannelTerms((-f_nom + ch.xdd_d - g.lam * ch.xtd) / b_hat, K, K_d)


LAW = make_sliding_law("smc", "smc", model_based_terms, uses_actuator_model=False)
