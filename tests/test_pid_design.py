"""The loop-shaped PID (mfsmc_jax/controllers/pid_design.py, the default gains) checked by the INDEPENDENT python-control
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

from mfsmc_jax.config import scenario as S
from mfsmc_jax.config.errors import ConfigError
from mfsmc_jax.controllers import pid_design as D
from mfsmc_jax.params import DEFAULT_PID, default_params

P = default_params()
PP = D.pole_placement_pid(P.model)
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


def test_pole_placement_misses_targets_on_reference(roll_reference):
    """The first release's pole placement, measured on the same reference (true plant, estimator
    in the loop): roll phase margin ~7 deg, downward gain margin ~1.5 dB, slowest mode tens of
    seconds."""
    r = _reference_margins(roll_reference, P, "phi", PP, nominal_lag=False)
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
    old = D.design_margins(P, PP)["phi"]
    r = _reference_margins(roll_reference, P, "phi", PP, nominal_lag=True)
    assert r.pm == pytest.approx(old.phase_margin, abs=1.0)


def test_gyro_derivative_model_agrees_with_reference(roll_reference, design):
    """The derivative from the gyro (measured_rate = 1), same gains: the design model's margins
    and slowest mode are the reference's (nominal lag), and the design model's explanation holds
    there too: the phase margin falls (the estimate's lead is lost) and a slow mode appears."""
    gyro = design.pid._replace(phi=design.pid.phi._replace(measured_rate=1.0))
    mine = D.design_margins(P, gyro)["phi"]
    r = _reference_margins(roll_reference, P, "phi", gyro, nominal_lag=True)
    assert r.pm == pytest.approx(mine.phase_margin, abs=1.0)
    assert r.gm_up == pytest.approx(mine.gain_margin_db, abs=1.0)
    assert r.slowest == pytest.approx(mine.slowest_time_constant, rel=0.05)
    assert mine.phase_margin < design.margins["phi"].phase_margin - 10.0
    assert mine.slowest_time_constant > 2 * design.margins["phi"].slowest_time_constant


def test_design_targets_and_altitude(design):
    for name in D.CHANNELS:
        m = design.margins[name]
        assert m.stable and m.phase_margin >= 45.0 - 0.05
        assert m.gain_margin_db >= 6.0 and m.gain_margin_low_db >= 6.0
        assert m.slowest_time_constant <= 5.0
    assert design.targets == {"phase_margin": 45.0, "gain_margin_db": 6.0, "max_time_constant": 5.0}


def test_default_gains_are_the_loop_shaped_design(design):
    """The stored DEFAULT_PID is what the design computes today on default_params()."""
    assert P.pid == DEFAULT_PID
    for name in D.CHANNELS:
        got, want = getattr(DEFAULT_PID, name), getattr(design.pid, name)
        np.testing.assert_allclose(got, want, rtol=1e-9, err_msg=name)
        assert got.rate_weight == 1.0


def test_pole_placement_variant_places_four_poles():
    """The first release's design: tau s^4 + s^3 + b kd s^2 + b kp s + b ki has a fourfold root
    at -1/(4 tau) (a fourfold root is ill-conditioned: 1e-3 relative), derivative on the estimate
    only; other channels keep it when only some are loop-shaped."""
    m = P.model._replace(tau=0.4)
    pp = D.pole_placement_pid(m)
    for name, b in (("z", 1 / m.mass), ("phi", 1 / m.Ix), ("theta", 1 / m.Iy), ("psi", 1 / m.Iz)):
        g = getattr(pp, name)
        roots = np.roots([m.tau, 1.0, b * g.kd, b * g.kp, b * g.ki])
        np.testing.assert_allclose(roots, -1.0 / (4 * m.tau), rtol=1e-3)
        assert g.rate_weight == 0.0 and g.tau_d == 0.01
    assert D.loop_shaped_pid(P, channels=("psi",)).phi == D.pole_placement_pid(P.model).phi


def test_scenario_names_a_design():
    """pid.design computes the gains on the scenario's final nominal model (in either order with
    the model keys), explicit gains win over it, and a wrong name is one clear error."""
    params, _ = S.scenario_from_table({"pid": {"design": "pole_placement"}, "model": {"tau": 0.4}})
    assert params.pid == D.pole_placement_pid(P.model._replace(tau=0.4))
    params, _ = S.scenario_from_table(
        {"pid": {"phi": {"kp": 0.5}}}, ["pid.design=pole_placement", "model.tau=0.4"]
    )
    assert params.pid.phi.kp == 0.5 and params.pid.psi == D.pole_placement_pid(params.model).psi
    params, _ = S.scenario_from_table({})
    assert params.pid == DEFAULT_PID
    with pytest.raises(
        ConfigError,
        match=r'pid.design = "pole_place": unknown PID design.*allowed: loop_shaped, pole_placement',
    ):
        S.scenario_from_table({}, ["pid.design=pole_place"])
    with pytest.raises(ConfigError, match=r"pid.design = 3: wrong type"):
        S.scenario_from_table({"pid": {"design": 3}})


def test_estimator_zero_pair_is_the_structural_limit():
    """E(s) of roll has the zeros cf s^2 + cf c s + c = 0: time constant 2/c = 3.4 s, below the
    5 s bound (the bound is achievable); a high-gain loop's slowest poles approach them."""
    ch = D.channel_models(P)["phi"]
    z = np.roots(ch.est_num)
    c = P.plant.kt / P.model.mass
    np.testing.assert_allclose(z.real, -c / 2.0)
    assert -1.0 / z.real[0] == pytest.approx(3.43, abs=0.01)


def test_true_output_step_matches_python_control():
    """The settling target's step response (``D.reference_step``) against the same continuous
    equivalent assembled with python-control's own algebra from the module docstring: plant
    ``b/((tau s + 1) s^2)``, ``E`` of the complementary filter with the drag lag, the PID's loop
    ``kp + ki/s + kd s/(td s + 1)`` on the estimate and set-point path ``kp + ki/s + c kd s``,
    delay ``d_eff + T/2`` as ``control.pade(d, 2)``; with and without the reference filter. To
    1e-6 of the unit step (the same model, two assemblies)."""
    import control

    p = default_params()
    ch = D.channel_models(p)["phi"]
    a = p.pid.phi
    s = control.tf("s")
    d = ch.delay + ch.dt / 2.0
    pade = control.tf(*control.pade(d, 2))
    plant = ch.b / ((ch.tau * s + 1) * s * s) * pade
    E = control.tf(list(ch.est_num), list(ch.est_den))
    c_y = a.kp + a.ki / s + a.kd * s / (a.tau_d * s + 1)
    c_r = a.kp + a.ki / s + a.rate_weight * a.kd * s
    t = np.arange(0.0, 30.0, 0.01)
    for filtered in (False, True):
        T = plant * c_r / (1 + plant * c_y * E) * (E if filtered else 1)
        want = control.step_response(control.minreal(T, verbose=False), t).outputs
        got = D.reference_step(ch, a, t, prefilter=filtered)
        assert np.max(np.abs(got - want)) <= 1e-6, filtered
    # the settling time reads that response: the last exit from the 2% band
    y = D.reference_step(ch, a, t)
    ts = D.settling_time(ch, a, horizon=29.99)
    assert np.all(np.abs(y[t >= ts] - 1.0) <= 0.02) and abs(y[np.searchsorted(t, ts) - 1] - 1.0) > 0.02
