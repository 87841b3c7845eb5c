"""What every control law shares: the channel limits and the protocol's types.

A control law is a pair of pure functions on ONE flight (batching happens only at the edge),
in the shape every component of the flight core has (sensors, estimator, laws)::

    init(est0, params, config) -> state
    step(state, ControlInputs(estimate, reference), params, config) -> (Inputs, state)
    diagnostics(state) -> Diagnostics                (S and boundary layer, NaN where n/a)

typed by the protocols :class:`InitFn`, :class:`StepFn` and :class:`DiagnosticsFn` (as optax
types a ``GradientTransformation``'s ``init`` and ``update``). Beside them a law declares how the
linear analysis (:mod:`mfsmc_jax.analysis.linear`) reads its state::

    linear(config) -> tags          a tree prefix of the state whose leaves are :class:`Linear`

(:class:`LinearFn`), or, where it has no Jacobian at hover, why not (``ControlLaw.not_linear``).

``params`` is the whole :class:`~mfsmc_jax.params.Params` tree (a law reads its own group and the
nominal ``model``), ``estimate`` an :class:`~mfsmc_jax.flight.estimator.Estimate`, ``reference`` a
:class:`~mfsmc_jax.flight.trajectory.Reference`, and ``config`` the static
:class:`~mfsmc_jax.params.SimConfig` (control period ``config.dt`` [s], law options).
"""

from __future__ import annotations

import math
from collections.abc import Callable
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


# Roles of a state leaf in the linear analysis (:class:`Linear`).
COORDINATE = "coordinate"  # a float scalar: one coordinate of the linear state
LINE = "line"  # a plant.DelayLine of (U1..U4) rows: rows are coordinates, column c in channel c
CONSTANT = "constant"  # held at its value in the trim's start state (e.g. a boolean flag)
OUTPUT = "output"  # written by a step, never read by the next (diagnostics): not propagated
DERIVED = "derived"  # recomputed from the rest of the state by ``derive(state)``


class Linear(NamedTuple):
    """How the linear analysis treats one leaf (or a whole subtree) of a law's state at hover.

    ``channel`` is the channel of a coordinate, 0..3 for z, phi, theta, psi (the input it
    belongs to, U1..U4); ``label`` its name in the analysis' layout, default its path in the
    state (``"act.now.U1"``), prefixed ``ctrl.``. A line's ``delay`` is the path in
    :class:`~mfsmc_jax.params.Params` of the delay [s] its rows are read at (``"model.delay"``),
    ``frozen`` that the law never propagates it (its rows keep their values: an identity).
    ``first_step``: the trim starts the leaf at its value after one step of the law at the initial
    estimate (as a flight's first tick sets it), not at ``init``'s.
    """

    role: str
    channel: int = -1
    label: str = ""
    delay: str = ""
    frozen: bool = False
    first_step: bool = False
    derive: Callable[[Any], Any] | None = None


def coordinate(channel: int, label: str = "", first_step: bool = False) -> Linear:
    """A float scalar leaf, one coordinate of the linear state in ``channel`` (0..3)."""
    return Linear(COORDINATE, channel, label, first_step=first_step)


def delay_line(delay: str, frozen: bool = False) -> Linear:
    """A ``plant.DelayLine`` of U1..U4 rows read at the delay ``delay`` (a Params path)."""
    return Linear(LINE, delay=delay, frozen=frozen)


def constant(first_step: bool = False) -> Linear:
    """A leaf held at its value in the trim's start state."""
    return Linear(CONSTANT, first_step=first_step)


def derived(derive: Callable[[Any], Any]) -> Linear:
    """A leaf recomputed as ``derive(state)`` from the state's other leaves."""
    return Linear(DERIVED, derive=derive)


OUTPUT_LEAF = Linear(OUTPUT)


class LinearFn(Protocol):
    """``linear(config) -> tags``: a tree prefix of the law's state with :class:`Linear` leaves."""

    def __call__(self, config: SimConfig, /) -> Any: ...


class ControlLaw(NamedTuple):
    """A controller: its name, its protocol functions, the parameter groups it reads, and how
    the linear analysis reads its state (``linear``) or why it cannot (``not_linear``).

    A plugin law (:mod:`mfsmc_jax.controllers.plugins`) also gives ``gains``, a NamedTuple class
    whose fields are its gains with float defaults (they live in ``params.laws.<name>``, group
    ``laws.<name>``), and ``limits``, the allowed range of each (gain name or fnmatch pattern ->
    :class:`~mfsmc_jax.params.Interval`; default: any finite number)."""

    name: str
    init: InitFn
    step: StepFn
    diagnostics: DiagnosticsFn
    groups: tuple[str, ...]  # Params fields holding its gains ("pid", "mfsmc", ...)
    linear: LinearFn | None = None
    not_linear: str = ""  # completes "controller NAME is ..." where ``linear`` is None
    gains: Any = None  # plugin laws: a NamedTuple class of float defaults, params.laws.<name>
    limits: Any = None  # plugin laws: {gain name or pattern: Interval}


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
