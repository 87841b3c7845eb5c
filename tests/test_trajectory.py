"""Desired trajectories against calculus: finite differences, endpoints, integrals.

All evaluations run in float64 (``x64`` fixture) so that a central difference with h = 1e-5 s is
accurate to about 1e-9 where the signal is smooth. At component edges the references are C2 but
not C3 (the quintic's third derivative jumps), so the difference of the rate there is only first
order in h; the tolerances below allow for that (|jump of x'''| h, about 1e-3 here).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mfsmc_jax.flight.trajectory import dof_reference, reference, smoothstep
from mfsmc_jax.params import DofTrajectory, Ramp, Sine, Step, default_trajectory

H = 1e-5  # s, finite-difference step

STEP = Step(t0=1.0, duration=1.5, amp=0.4)
RAMP = Ramp(t0=2.0, t1=5.0, rate=0.1, blend=0.5)
SINE = Sine(t0=3.5, t1=8.5, amp=0.05, freq=0.2, fade=1.0)
COMPONENTS = {
    "step": (DofTrajectory(base=1.0, steps=(STEP,)), (STEP.t0, STEP.t0 + STEP.duration)),
    "ramp": (
        DofTrajectory(ramps=(RAMP,)),
        (RAMP.t0, RAMP.t0 + RAMP.blend, RAMP.t1, RAMP.t1 + RAMP.blend),
    ),
    "sine": (
        DofTrajectory(sines=(SINE,)),
        (SINE.t0, SINE.t0 + SINE.fade, SINE.t1 - SINE.fade, SINE.t1),
    ),
    # two overlapping components of different kinds: the sum must still differentiate
    "mixed": (DofTrajectory(base=-0.2, steps=(STEP,), sines=(SINE,)), (STEP.t0, SINE.t0)),
}


_dof_reference = jax.jit(dof_reference)
_reference = jax.jit(reference)
_smoothstep = jax.jit(smoothstep)


def _eval(traj, t):
    r = _dof_reference(traj, jnp.asarray(t))
    return np.asarray(r.x), np.asarray(r.xd), np.asarray(r.xdd)


@pytest.mark.parametrize("name", list(COMPONENTS))
def test_derivatives_match_finite_differences(name, x64, rng):
    traj, edges = COMPONENTS[name]
    t = np.concatenate([rng.uniform(0.0, 10.0, 200), np.asarray(edges)])
    x, xd, xdd = _eval(traj, t)
    xp, xdp, _ = _eval(traj, t + H)
    xm, xdm, _ = _eval(traj, t - H)
    fd_x = (xp - xm) / (2 * H)
    fd_xd = (xdp - xdm) / (2 * H)
    scale_d = max(np.abs(xd).max(), 1e-12)
    scale_dd = max(np.abs(xdd).max(), 1e-12)
    assert scale_d > 1e-3  # the test points do see the component move
    np.testing.assert_allclose(fd_x, xd, rtol=0, atol=1e-7 * scale_d)
    np.testing.assert_allclose(fd_xd, xdd, rtol=0, atol=2e-3 * scale_dd)
    # away from the edges the rate's difference is second order as well
    far = np.min(np.abs(t[:, None] - np.asarray(edges)[None, :]), axis=1) > 10 * H
    np.testing.assert_allclose(fd_xd[far], xdd[far], rtol=0, atol=1e-6 * scale_dd)


@pytest.mark.parametrize("name", list(COMPONENTS))
def test_rate_integrates_to_the_value(name, x64):
    """Trapezoidal integrals of xd, xdd over [0, 10] s equal the changes of x, xd."""
    traj, _ = COMPONENTS[name]
    t = np.linspace(0.0, 10.0, 200_001)
    x, xd, xdd = _eval(traj, t)
    dt = t[1] - t[0]
    integral_xd = np.sum(0.5 * (xd[1:] + xd[:-1])) * dt
    integral_xdd = np.sum(0.5 * (xdd[1:] + xdd[:-1])) * dt
    assert integral_xd == pytest.approx(x[-1] - x[0], abs=1e-9)
    assert integral_xdd == pytest.approx(xd[-1] - xd[0], abs=1e-8)


def test_smoothstep_endpoints_and_shape(x64):
    u = jnp.asarray([-1.0, 0.0, 0.5, 1.0, 2.0])
    s, ds, dds = (np.asarray(a) for a in _smoothstep(u))
    np.testing.assert_array_equal(s, [0.0, 0.0, 0.5, 1.0, 1.0])
    np.testing.assert_array_equal(ds[[0, 1, 3, 4]], 0.0)
    np.testing.assert_array_equal(dds[[0, 1, 3, 4]], 0.0)
    assert ds[2] == pytest.approx(30 / 16)  # s'(1/2) = 30 u^2 (1-u)^2
    fine = np.linspace(0.0, 1.0, 1001)
    s_fine = np.asarray(_smoothstep(jnp.asarray(fine))[0])
    assert np.all(np.diff(s_fine) >= 0.0)  # monotone
    np.testing.assert_allclose(s_fine + s_fine[::-1], 1.0, atol=1e-14)  # s(u) + s(1-u) = 1


def test_step_reaches_its_amplitude_and_rests(x64):
    traj = DofTrajectory(base=1.0, steps=(STEP,))
    before = np.linspace(-2.0, STEP.t0, 50)
    after = np.linspace(STEP.t0 + STEP.duration, 30.0, 50)
    for t, value in ((before, 1.0), (after, 1.0 + STEP.amp)):
        x, xd, xdd = _eval(traj, t)
        np.testing.assert_allclose(x, value, rtol=0, atol=1e-15)
        np.testing.assert_array_equal(xd, 0.0)
        np.testing.assert_array_equal(xdd, 0.0)
    # half way through, half the amplitude, at the peak rate 15/8 amp/duration
    x, xd, _ = _eval(traj, STEP.t0 + STEP.duration / 2)
    assert x == pytest.approx(1.0 + STEP.amp / 2)
    assert xd == pytest.approx(15 / 8 * STEP.amp / STEP.duration)


def test_ramp_displacement_and_rate(x64):
    traj = DofTrajectory(ramps=(RAMP,))
    x, xd, xdd = _eval(traj, np.array([-1.0, RAMP.t0, 3.5, 20.0, 100.0]))
    assert x[0] == 0.0 and x[1] == 0.0
    # total displacement = rate (t1 - t0), whatever the blend
    np.testing.assert_allclose(x[3:], RAMP.rate * (RAMP.t1 - RAMP.t0), rtol=1e-14)
    np.testing.assert_array_equal(xd[[0, 1, 3, 4]], 0.0)
    # between the blended corners the rate is exactly `rate` and the acceleration zero
    mid = np.linspace(RAMP.t0 + RAMP.blend, RAMP.t1, 20)
    _, xd_mid, xdd_mid = _eval(traj, mid)
    np.testing.assert_allclose(xd_mid, RAMP.rate, rtol=1e-14)
    np.testing.assert_allclose(xdd_mid, 0.0, atol=1e-14)


def test_sine_envelope(x64):
    traj = DofTrajectory(sines=(SINE,))
    outside = np.concatenate([np.linspace(0.0, SINE.t0, 20), np.linspace(SINE.t1, 20.0, 20)])
    x, xd, xdd = _eval(traj, outside)
    np.testing.assert_allclose(np.stack([x, xd, xdd]), 0.0, atol=1e-15)
    inside = np.linspace(SINE.t0 + SINE.fade, SINE.t1 - SINE.fade, 50)
    x, xd, _ = _eval(traj, inside)
    w = 2 * np.pi * SINE.freq
    np.testing.assert_allclose(x, SINE.amp * np.sin(w * (inside - SINE.t0)), atol=1e-14)
    np.testing.assert_allclose(xd, SINE.amp * w * np.cos(w * (inside - SINE.t0)), atol=1e-14)


def test_default_scenario_constant_after_8_5_s(x64):
    """Every reference of the default scenario is at rest from 8.5 s on (docstring of params)."""
    traj = default_trajectory()
    t = jnp.asarray(np.linspace(8.5, 40.0, 300))
    r = _reference(traj, t)
    end = {"z": 1.0, "phi": 0.0, "theta": 0.0, "psi": 0.3}  # climb and descend; yaw ramp 0.3 rad
    for dof, value in end.items():
        ref = getattr(r, dof)
        np.testing.assert_allclose(np.asarray(ref.x), value, atol=1e-14, err_msg=dof)
        np.testing.assert_allclose(np.asarray(ref.xd), 0.0, atol=1e-14, err_msg=dof)
        np.testing.assert_allclose(np.asarray(ref.xdd), 0.0, atol=1e-14, err_msg=dof)
    # and it does move before: the scenario is not trivially constant
    early = _reference(traj, jnp.asarray(np.linspace(0.0, 8.4, 300)))
    for dof in end:
        assert np.ptp(np.asarray(getattr(early, dof).x)) > 0.01, dof
    # starts in hover at 1 m, at rest
    r0 = _reference(traj, jnp.asarray(0.0))
    assert float(r0.z.x) == 1.0
    assert all(float(getattr(r0, d).xd) == 0.0 for d in end)
