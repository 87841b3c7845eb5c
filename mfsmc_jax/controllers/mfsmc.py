"""The paper's two model-free sliding mode laws (section 2.2), per channel.

Both replace the model of conventional SMC by measured quantities and use the estimated applied
inputs u_{k-1} = u_hat(t_k) and u_{k-2} = u_hat(t_{k-1}) of the controllers' actuator model
(:mod:`.sliding`). The boundary layer, clipping and actuator model are in
:func:`~mfsmc_jax.controllers.sliding.make_sliding_law`.

Input-based (after Reis; Eqs. 6-7)::

    u_k = b_hat^-1 [-S' - (K - phi') sat(S, phi)] + 2 u_{k-1} - u_{k-2}
    K   = |(1 - beta) S'| + |b_hat sigma (u_{k-2} - u_{k-1})| + beta eta

State-based (after Precup et al.; Eqs. 9-14), with the sign typo of Eq. 10 fixed: for
``x'' = f + b u`` the estimate of the drift is ``f_hat = x_hat'' - b_hat u_applied``::

    u = b_hat^-1 [-f_hat + xdd_d - lam xt' - (K - phi') sat(S, phi)]
    K = |beta - 1| |f_hat - xdd_d + lam xt'| + |beta sigma f_hat| + beta eta

Substituting f_hat shows how alike the two are: the state-based law is
``u = u_hat - b_hat^-1 (S' + (K - phi') sat)``, the input-based one adds the extrapolation
``u_hat(t_k) - u_hat(t_{k-1})`` (paper 4.3: "very similar").
"""

from __future__ import annotations

import jax.numpy as jnp

from mfsmc_jax.controllers.sliding import Channel, ChannelTerms, make_sliding_law
from mfsmc_jax.params import SlidingParams


def input_based_terms(ch: Channel, b_hat, beta, u_now, u_prev, f_nom, g: SlidingParams):
    """Eqs. 6-7 for one channel (``f_nom`` unused: the law is model-free)."""
    del f_nom
    memory = jnp.abs(b_hat * g.sigma * (u_prev - u_now))
    K = jnp.abs((1.0 - beta) * ch.Sd) + memory + beta * g.eta
    return ChannelTerms(-ch.Sd / b_hat + 2.0 * u_now - u_prev, K, memory + beta * g.eta)


def f_hat(xdd_hat, b_hat, u_applied):
    """Estimated drift ``f_hat = x_hat'' - b_hat u`` (Eq. 10 with its sign fixed)."""
    return xdd_hat - b_hat * u_applied


def state_based_terms(ch: Channel, b_hat, beta, u_now, u_prev, f_nom, g: SlidingParams):
    """Eqs. 13-14 for one channel (``f_nom`` unused: the drift is measured, not modelled)."""
    del u_prev, f_nom
    xdd_hat = ch.xtdd + ch.xdd_d
    f = f_hat(xdd_hat, b_hat, u_now)
    robust = jnp.abs(beta * g.sigma * f) + beta * g.eta
    K = jnp.abs(beta - 1.0) * jnp.abs(f - ch.xdd_d + g.lam * ch.xtd) + robust
    K_d = jnp.abs(beta - 1.0) * jnp.abs(f - ch.xdd_d) + robust
    return ChannelTerms((-f + ch.xdd_d - g.lam * ch.xtd) / b_hat, K, K_d)


INPUT_LAW = make_sliding_law("mfsmc_input", "mfsmc", input_based_terms, uses_actuator_model=True)
STATE_LAW = make_sliding_law("mfsmc_state", "mfsmc", state_based_terms, uses_actuator_model=True)
