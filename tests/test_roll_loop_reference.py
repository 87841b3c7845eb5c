"""Checks of the linear roll-loop reference (tests/roll_loop_reference.py) against analytic facts.

python-control and numpy only (no simulation code). Every check compares the hand-assembled
state space with something derived independently: the pole-placement design of
``controllers.pid_design.pole_placement_pid``, closed-form characteristic polynomials of the sliding laws with a perfect
actuator model, the exact (Pade-free) transfer functions, ``control.pade`` itself, and the
classical delay margin (phase margin / crossover frequency).
"""

from __future__ import annotations

import itertools
import math

import control
import numpy as np
import pytest
import roll_loop_reference as R

from mfsmc_jax.controllers.pid_design import pole_placement_pid
from mfsmc_jax.params import default_params

P = default_params()
PP = P._replace(pid=pole_placement_pid(P.model))  # the first release's PID, the figures below
T = 1.0 / R.CONTROL_RATE


def _ideal_actuator_model(p=P):
    """The controllers' model equals the plant: same lag and inertia, no delay, no uncertainty."""
    return p._replace(model=p.model._replace(tau=p.actuator.tau, delay=0.0, uncertainty=0.0, Ix=p.plant.Ix))


def _match_poles(got, want, tol):
    """Every pole in ``want`` has a distinct partner in ``got`` within ``tol`` (relative)."""
    got = list(got)
    for w in want:
        k = int(np.argmin([abs(g - w) for g in got]))
        assert abs(got[k] - w) <= tol * max(1.0, abs(w)), (w, got)
        got.pop(k)
    return got


# --------------------------------------------------------------------------------------------
# Building blocks


@pytest.mark.parametrize("delay", [0.003, 0.2, 0.5])
@pytest.mark.parametrize("order", [1, 3, 10])
def test_pade_cascade_is_control_pade(delay, order):
    A, B, C, D = R.pade_delay(delay, order)
    assert A.shape == (order, order)
    assert np.all(np.linalg.eigvals(A).real < 0)
    num, den = control.pade(delay, order)
    for w in (0.1, 3.0, 30.0, 300.0, 3000.0):
        s = 1j * w
        h = (C @ np.linalg.solve(s * np.eye(order) - A, B) + D)[0, 0]
        assert h == pytest.approx(np.polyval(num, s) / np.polyval(den, s), abs=1e-12)
        assert abs(h) == pytest.approx(1.0, abs=1e-12)  # all-pass
    if order == 10:  # accurate for w d up to a few radians
        w = 3.0 / delay
        h = (C @ np.linalg.solve(1j * w * np.eye(order) - A, B) + D)[0, 0]
        assert h == pytest.approx(np.exp(-3.0j), abs=1e-9)


def test_zero_delay_has_no_state():
    A, _, _, D = R.pade_delay(0.0, 10)
    assert A.shape == (0, 0) and D[0, 0] == 1.0


@pytest.mark.parametrize("law", R.LAWS)
@pytest.mark.parametrize(
    "options",
    [
        {},
        {"estimator": False},
        {"drag": False},
        {"derivative_filter": False},
        {"extrapolation": "first_order"},
    ],
)
def test_state_space_matches_closed_form_transfer_function(law, options):
    """The assembled open loop and the transfer functions written out by hand agree."""
    L = R.open_loop(law, 1.3, None, 10, **options)
    w = np.logspace(-2, 3, 25)
    ss = np.array([L(1j * x) for x in w]).ravel()
    exact = R.loop_response(law, w, 1.3, None, **options)
    np.testing.assert_allclose(ss, exact, rtol=1e-8)


@pytest.mark.parametrize("law", R.LAWS)
def test_no_spurious_pole_at_zero_and_integral_action(law):
    """The CF is built on phi, so no integrator artefact; every law rejects a constant
    disturbance moment (PID integrator; the model-free laws' implicit integrator 1/(1 - G_m))."""
    sys = R.roll_loop(law, 0.003)
    p = np.linalg.eigvals(sys.A)
    assert np.min(np.abs(p)) > 1e-2
    dc = sys.C @ np.linalg.solve(-sys.A, sys.B) + sys.D  # outputs phi, phi_hat, u, U2 per N m
    assert abs(dc[0, 0]) < 1e-9 and abs(dc[1, 0]) < 1e-9
    assert dc[2, 0] == pytest.approx(-1.0) and dc[3, 0] == pytest.approx(-1.0)
    pade = sum(s.startswith(("input_delay.", "model_delay.", "period.")) for s in sys.state_labels)
    # rotor, phi, phi', vy, cf_err, angacc + (pid.int, pid.dfilt | u_hat)
    physical = {"pid": 8, "mfsmc_state": 7, "mfsmc_input": 7}[law]
    assert sys.nstates - pade == physical
    assert pade == {"pid": 10, "mfsmc_state": 20, "mfsmc_input": 30}[law]


# --------------------------------------------------------------------------------------------
# Analytic closed loops


def test_pid_poles_are_the_pole_placement_design():
    """Perfect feedback, exact derivative, plant lag = model lag, no delay: the characteristic
    polynomial is tau s^4 + s^3 + b kd s^2 + b kp s + b ki = tau (s + a)^4, a = 1/(4 tau), for
    the pole-placement gains."""
    p = PP._replace(actuator=PP.actuator._replace(tau=P.model.tau))
    ev = R.closed_loop_poles("pid", 0.0, params=p, estimator=False, derivative_filter=False)
    a = 1.0 / (4.0 * P.model.tau)
    assert len(ev) == 4
    np.testing.assert_allclose(np.poly(ev).real, np.poly([-a] * 4), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(ev, -a, atol=1e-3)  # a 4-fold root: eigvals scatter ~ eps^(1/4)
    # with the plant's own 0.25 s lag the design no longer holds: the check can fail
    ev = R.closed_loop_poles("pid", 0.0, params=PP, estimator=False, derivative_filter=False)
    assert np.max(np.abs(ev + a)) > 0.05
    # the derivative filter only adds its fast pole near -1/tau_d
    ev = R.closed_loop_poles("pid", 0.0, params=p, estimator=False)
    fast = ev[np.argmin(ev.real)]
    assert fast.real == pytest.approx(-1.0 / P.pid.phi.tau_d, rel=0.01)


def test_pid_slow_ringing_is_the_one_of_test_closed_loop():
    """The drag-lag / complementary-filter ringing that tests/test_closed_loop.py measures in the
    simulator with the pole-placement PID (its own linear model: -0.024 +- 0.584j rad/s) is this
    model's dominant pair."""
    ev = R.closed_loop_poles("pid", 0.0, params=PP)
    slow = ev[np.argmax(ev.real)]
    assert slow.real == pytest.approx(-0.0238, abs=5e-4)
    assert abs(slow.imag) == pytest.approx(0.5845, abs=5e-4)


@pytest.mark.parametrize("lam", [0.5, 1.0, 3.0])
def test_state_law_with_perfect_model_is_pd_behind_the_lag(lam):
    """Perfect feedback and actuator model: u_hat = U2 and phidd_hat = U2/Ix, so the law is
    u = -Ix (2 lam phi' + lam^2 phi): s^2 (tau s + 1) + 2 lam s + lam^2 = 0, plus the hidden
    mode of u_hat - U2 at -1/tau."""
    tau = P.actuator.tau
    ev = R.closed_loop_poles("mfsmc_state", 0.0, lam, _ideal_actuator_model(), estimator=False)
    want = list(np.roots([tau, 1.0, 2 * lam, lam**2])) + [-1.0 / tau]
    assert not _match_poles(ev, want, 1e-7)


@pytest.mark.parametrize("lam", [0.5, 1.0, 3.0])
def test_input_law_first_order_extrapolation_shortens_the_lag(lam):
    """The same with u = u_hat + T u_hat' - ...: s^2 ((tau - T) s + 1) + 2 lam s + lam^2 = 0."""
    tau = P.actuator.tau
    ev = R.closed_loop_poles(
        "mfsmc_input",
        0.0,
        lam,
        _ideal_actuator_model(),
        estimator=False,
        extrapolation="first_order",
    )
    want = list(np.roots([tau - T, 1.0, 2 * lam, lam**2])) + [-1.0 / tau]
    assert not _match_poles(ev, want, 1e-7)
    # the exact one-period delay: s^2 (tau s + e^{-sT}) + 2 lam s + lam^2 = 0 (Newton from above)
    ev = R.closed_loop_poles("mfsmc_input", 0.0, lam, _ideal_actuator_model(), estimator=False)
    for z in np.roots([tau - T, 1.0, 2 * lam, lam**2]):
        for _ in range(30):
            f = z**2 * (tau * z + np.exp(-z * T)) + 2 * lam * z + lam**2
            df = 3 * tau * z**2 + 2 * z * np.exp(-z * T) - T * z**2 * np.exp(-z * T) + 2 * lam
            z = z - f / df
        assert np.min(np.abs(ev - z)) < 1e-7 * max(1.0, abs(z))


@pytest.mark.parametrize("law", R.LAWS)
@pytest.mark.parametrize("delay", [0.003, 0.2, 0.3])
def test_dominant_pole_solves_the_exact_characteristic_equation(law, delay):
    """The rightmost pole of the Pade model is a root of 1 + L(s) e^{-s d} = 0 with exact
    delays (so it is physical, not a Pade artefact)."""
    ev = R.closed_loop_poles(law, delay)
    p = ev[np.argmax(ev.real)]
    char = 1.0 + R.loop_transfer(law, p) * np.exp(-p * delay)
    assert abs(char) < 1e-7


# --------------------------------------------------------------------------------------------
# Margins


@pytest.mark.parametrize(
    "law, delay",
    [
        ("mfsmc_state", 0.19),
        ("mfsmc_state", 0.2),
        ("mfsmc_state", 0.21),
        ("mfsmc_state", 0.25),
        ("mfsmc_input", 0.2),
        ("pid", 0.3),
    ],
)
def test_dominant_mode_converges_in_pade_order(law, delay):
    modes = np.array([R.dominant_mode(law, delay, pade_order=n) for n in (6, 8, 10, 12)])
    np.testing.assert_allclose(modes, np.broadcast_to(modes[-1], modes.shape), atol=1e-8)
    # a low order is visibly off: the convergence check has teeth
    low = R.dominant_mode(law, delay, pade_order=1)
    assert abs(low[0] - modes[-1][0]) > 1e-5


@pytest.mark.parametrize("law", ["pid", "mfsmc_state"])
def test_margin_converges_in_pade_order(law):
    margins = [R.delay_margin(law, pade_order=n, tol=1e-5) for n in (4, 6, 8, 10)]
    np.testing.assert_allclose(margins, margins[-1], atol=2e-5)


@pytest.mark.parametrize(
    "law, lam", [("pid", 1.0)] + [(law, lam) for law in R.LAWS[1:] for lam in (0.5, 1.0, 3.0)]
)
def test_margin_is_phase_margin_over_crossover(law, lam):
    """With one (destabilising) gain crossover, the delay margin is PM / w_c; the Pade bisection,
    the exact L(jw) and control.stability_margins all agree (lam does not enter the PID)."""
    cs = R.gain_crossovers(law, lam)
    assert len(cs) == 1 and cs[0].destabilising
    exact = cs[0].delay
    tol = 1e-4
    assert R.delay_margin(law, lam, tol=tol) == pytest.approx(exact, abs=tol)
    # python-control's margins on the Pade open loop (order 3: stability_margins works on
    # polynomials, and the 3 ms model delay needs no more)
    _, pm, _, _, wgc, _ = control.stability_margins(R.open_loop(law, lam, pade_order=3))
    assert math.radians(pm) / wgc == pytest.approx(exact, rel=1e-5)
    assert wgc == pytest.approx(cs[0].w, rel=1e-6)
    # just past the margin the crossing mode has the crossover frequency
    growth, hz = R.dominant_mode(law, exact + 1e-3, lam)
    assert growth > 0 and hz == pytest.approx(cs[0].w / (2 * math.pi), rel=0.01)
    growth, _ = R.dominant_mode(law, exact - 1e-3, lam)
    assert growth < 0


def test_expected_figures():
    """The earlier independent analysis: mfsmc_state (lam = 1) loses stability between 0.19 and
    0.21 s near 0.68 Hz; the pole-placement PID's slowest mode past its margin grows at
    0.001-0.006/s; the loop-shaped default's margin is about PM / w_c (47.7 deg at 3.9 rad/s:
    0.21 s, less the 3 ms delay) and past it the mode that grows is the crossover mode, not a
    slow one (first guessed 0.1-0.2 s; measured 0.204 s, 0.66 Hz)."""
    d = R.delay_margin("mfsmc_state", 1.0)
    assert 0.19 < d < 0.21
    assert R.dominant_mode("mfsmc_state", 0.19)[0] < 0 < R.dominant_mode("mfsmc_state", 0.21)[0]
    assert R.dominant_mode("mfsmc_state", d + 1e-3)[1] == pytest.approx(0.68, abs=0.02)
    d_pid = R.delay_margin("pid", params=PP)
    growth, hz = R.dominant_mode("pid", min(d_pid + 0.05, 0.5), params=PP)
    assert 0.001 < growth < 0.006 and hz == pytest.approx(0.096, abs=0.002)
    d_new = R.delay_margin("pid")
    growth, hz = R.dominant_mode("pid", d_new + 0.01)
    print(f"loop-shaped PID: delay margin {d_new:.4f} s, then {growth:.3f}/s at {hz:.3f} Hz")
    wc = R.gain_crossovers("pid")[-1].w
    assert 0.18 < d_new < 0.23 and growth > 0 and hz == pytest.approx(wc / (2 * math.pi), rel=0.1)
    # a larger lam is faster and less robust to delay
    margins = [R.delay_margin("mfsmc_state", lam) for lam in (0.5, 1.0, 2.0, 3.0)]
    assert all(a > b for a, b in itertools.pairwise(margins))


def test_delay_margin_edge_cases():
    assert math.isnan(R.delay_margin("mfsmc_state", 1.0, hi=0.15))  # stable throughout
    assert R.delay_margin("mfsmc_state", 1.0, lo=0.3) == 0.3  # unstable already at lo
    with pytest.raises(ValueError):
        R.roll_loop("smc", 0.0)
