"""The loop-shaped PID (mfsmc_jax/analysis/pid_design.py) checked by the INDEPENDENT python-control
reference of the roll loop (tests/roll_loop_reference.py, public functions only).

The reference takes a ``Params`` tree: its roll loop uses ``pid.phi`` and ``plant.Ix``, so pitch is
checked by putting the pitch inertia and gains in those slots (same structure, docs/model.md §4),
and yaw with ``estimator=False`` (the magnetometer measures psi: the complementary filter is the
identity for yaw). The altitude loop has no independent reference (it is checked on the design
model only).

The reference is continuous: the loop is closed through ``e^{-s d}`` with ``d = delay.input + T``,
``T = 1/400 s`` (its docstring: the holds add about one control period of effective delay).
Tolerances, fixed before the results were seen: phase margin >= 45 - 1 deg, gain margins
>= 6 - 0.3 dB, slowest closed-loop time constant <= 5 s * 1.1 (the design model and the reference
differ by the discrete holds and, on the true plant, by the rotor lag 0.25 s against 0.3 s).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import pytest

from mfsmc_jax.analysis import pid_design as D
from mfsmc_jax.params import default_params, pid_design

P = default_params()
T = 1.0 / 400.0
PM_TOL, GM_TOL, TC_TOL = 1.0, 0.3, 1.1
W = np.logspace(-3, 3, 20000)


class RefMargins(NamedTuple):
    pm: float  # deg, smallest over gain crossovers
    gm_up: float  # dB
    gm_low: float  # dB
    slowest: float  # s, -1/max Re(pole)
    stable: bool


@pytest.fixture(scope="module")
def design():
    return D.loop_shaped_design(P)


def _axis_params(p, axis: str, pid):
    """A params whose roll slots hold the channel ``axis`` (reference options for it)."""
    inertia = {"phi": "Ix", "theta": "Iy", "psi": "Iz"}[axis]
    I_plant, I_model = getattr(p.plant, inertia), getattr(p.model, inertia)
    q = p._replace(
        plant=p.plant._replace(Ix=I_plant),
        model=p.model._replace(Ix=I_model),
        pid=p.pid._replace(phi=getattr(pid, axis)),
    )
    return q, {"estimator": axis != "psi"}


def _reference_margins(R, p, axis, pid, *, nominal_lag: bool) -> RefMargins:
    if nominal_lag:  # the loop the designer modelled: rotor lag = model.tau
        p = p._replace(actuator=p.actuator._replace(tau=p.model.tau))
    q, opts = _axis_params(p, axis, pid)
    d = q.delay.input + T
    L = R.loop_response("pid", W, params=q, **opts) * np.exp(-1j * W * d)
    m = np.log(np.abs(L))
    gc = np.nonzero(np.sign(m[1:]) != np.sign(m[:-1]))[0]
    pm = min(math.pi - abs(np.angle(L[i])) for i in gc)
    im = L.imag
    pc = np.nonzero((np.sign(im[1:]) != np.sign(im[:-1])) & (L.real[:-1] < 0))[0]
    g = [abs(L[i].real) for i in pc]
    up = min((-20 * math.log10(x) for x in g if x < 1), default=math.inf)
    low = min((20 * math.log10(x) for x in g if x > 1), default=math.inf)
    poles = R.closed_loop_poles("pid", d, params=q, **opts)
    re = float(np.max(poles.real))
    return RefMargins(math.degrees(pm), up, low, -1.0 / re if re < 0 else math.inf, re < 0)


@pytest.mark.parametrize("nominal_lag", [True, False], ids=["model_lag_0.3s", "true_lag_0.25s"])
@pytest.mark.parametrize("axis", ["phi", "theta", "psi"])
def test_loop_shaped_meets_targets_on_reference(roll_reference, design, axis, nominal_lag):
    r = _reference_margins(roll_reference, P, axis, design.pid, nominal_lag=nominal_lag)
    assert r.stable
    assert r.pm >= 45.0 - PM_TOL, r
    assert r.gm_up >= 6.0 - GM_TOL and r.gm_low >= 6.0 - GM_TOL, r
    assert r.slowest <= 5.0 * TC_TOL, r


def test_today_pid_misses_targets_on_reference(roll_reference):
    """Today's pole placement, measured on the same reference (true plant, estimator in the loop):
    roll phase margin ~7 deg, downward gain margin ~1.5 dB, slowest mode tens of seconds."""
    r = _reference_margins(roll_reference, P, "phi", P.pid, nominal_lag=False)
    assert r.stable
    assert r.pm < 15.0, r
    assert r.gm_low < 6.0, r
    assert r.slowest > 20.0, r


def test_design_model_agrees_with_reference(roll_reference, design):
    """The design model's own margins (nominal lag) are those the reference finds (nominal lag)."""
    for axis in ("phi", "theta", "psi"):
        mine = design.margins[axis]
        r = _reference_margins(roll_reference, P, axis, design.pid, nominal_lag=True)
        assert r.pm == pytest.approx(mine.phase_margin, abs=1.0)
        # the upper gain margin sits at a phase crossover of tens of rad/s, where the discrete
        # derivative and hold (design model) and d + T (reference) differ most: within 1 dB
        assert r.gm_up == pytest.approx(mine.gain_margin_db, abs=1.0)
        assert r.slowest == pytest.approx(mine.slowest_time_constant, rel=0.05)
    old = D.design_margins(P)["phi"]
    r = _reference_margins(roll_reference, P, "phi", P.pid, nominal_lag=True)
    assert r.pm == pytest.approx(old.phase_margin, abs=1.0)


def test_design_targets_and_altitude(design):
    for name in D.CHANNELS:
        m = design.margins[name]
        assert m.stable and m.phase_margin >= 45.0 - 0.05
        assert m.gain_margin_db >= 6.0 and m.gain_margin_low_db >= 6.0
        assert m.slowest_time_constant <= 5.0
    assert design.targets == {"phase_margin": 45.0, "gain_margin_db": 6.0, "max_time_constant": 5.0}


def test_additive_defaults_unchanged():
    """The default stays the pole placement; the new design is only a named variant."""
    assert P.pid == pid_design(P.model)
    assert D.loop_shaped_pid(P, channels=("psi",)).phi == P.pid.phi


def test_estimator_zero_pair_is_the_structural_limit():
    """E(s) of roll has the zeros cf s^2 + cf c s + c = 0: time constant 2/c = 3.4 s, below the
    5 s bound (the bound is achievable); a high-gain loop's slowest poles approach them."""
    ch = D.channel_models(P)["phi"]
    z = np.roots(ch.est_num)
    c = P.plant.kt / P.model.mass
    np.testing.assert_allclose(z.real, -c / 2.0)
    assert -1.0 / z.real[0] == pytest.approx(3.43, abs=0.01)
