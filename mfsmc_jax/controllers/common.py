"""What every control law shares: the channel limits and the protocol's types.

A control law is a pair of pure functions on ONE flight (batching happens only at the edge),
in the shape every component of the flight core has (sensors, estimator, laws)::

    init(est0, params, config) -> state
    step(state, ControlInputs(estimate, reference), params, config) -> (Inputs, state)
    diagnostics(state) -> Diagnostics                (S and boundary layer, NaN where n/a)

typed by the protocols :class:`InitFn`, :class:`StepFn` and :class:`DiagnosticsFn` (as optax
types a ``GradientTransformation``'s ``init`` and ``update``).

``params`` is the whole :class:`~mfsmc_jax.params.Params` tree (a law reads its own group and the
nominal ``model``), ``estimate`` an :class:`~mfsmc_jax.flight.estimator.Estimate`, ``reference`` a
:class:`~mfsmc_jax.flight.trajectory.Reference`, and ``config`` the static
:class:`~mfsmc_jax.params.SimConfig` (control period ``config.dt`` [s], law options).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, NamedTuple, Protocol

import jax.numpy as jnp

from mfsmc_jax.params import Params, QuadParams, SimConfig

if TYPE_CHECKING:
    from mfsmc_jax.flight.estimator import Estimate
    from mfsmc_jax.flight.plant import Inputs
    from mfsmc_jax.flight.trajectory import Reference

State = Any  # a law's own pytree of arrays (PIDState, SlidingState, ...)


class Diagnostics(NamedTuple):
    """Per-DOF sliding variable S and boundary-layer width phi at the latest tick (NaN: n/a)."""

    S: tuple
    phi: tuple


def no_diagnostics(like) -> Diagnostics:
    """Diagnostics of a law without a sliding variable: NaN everywhere."""
    nan = jnp.full_like(like, jnp.nan)
    return Diagnostics((nan,) * 4, (nan,) * 4)


class ControlInputs(NamedTuple):
    """What a law reads at a tick: the estimate and the desired trajectory."""

    est: Estimate
    ref: Reference


class InitFn(Protocol):
    def __call__(self, est0: Estimate, params: Params, config: SimConfig) -> State: ...


class StepFn(Protocol):
    def __call__(
        self, state: State, /, inputs: ControlInputs, params: Params, config: SimConfig
    ) -> tuple[Inputs, State]: ...


class DiagnosticsFn(Protocol):
    def __call__(self, state: State, /) -> Diagnostics: ...


class ControlLaw(NamedTuple):
    """A controller: its name, its protocol functions, and the parameter groups it reads."""

    name: str
    init: InitFn
    step: StepFn
    diagnostics: DiagnosticsFn
    groups: tuple[str, ...]  # Params fields holding its gains ("pid", "mfsmc", ...)


class ChannelLimits(NamedTuple):
    """Largest achievable (U1, |U2|, |U3|, |U4|) with every rotor in ``[0, t_max]``."""

    u1_max: float
    u2_max: float
    u3_max: float
    u4_max: float


def channel_limits(p: QuadParams) -> ChannelLimits:
    """Thrust in ``[0, 4 t_max]``; each moment from two rotors at ``t_max`` and two at zero."""
    a = p.arm / math.sqrt(2.0)
    k = p.ct / p.cf
    return ChannelLimits(4.0 * p.t_max, 2.0 * a * p.t_max, 2.0 * a * p.t_max, 2.0 * k * p.t_max)


def channel_bounds(p: QuadParams):
    """(lower, upper) bound of each channel U1..U4, in that order."""
    lim = channel_limits(p)
    return (
        (jnp.zeros_like(lim.u1_max), lim.u1_max),
        (-lim.u2_max, lim.u2_max),
        (-lim.u3_max, lim.u3_max),
        (-lim.u4_max, lim.u4_max),
    )
