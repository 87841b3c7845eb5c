"""The loop's linear stability (the mfsmc_jax.analysis.linear package): the carry's tags, the trim, the structure of the Jacobian,
the differentiator's stand-in, and known answers.

Known answers: the PID's attitude poles under ideal conditions against a hand-built discrete
model of the pole placement; the mfsmc_state roll mode's delay margin (0.19-0.21 s, ~0.68 Hz);
the linear growth rate against a noise-free flight; the delay margins of mfsmc_state,
mfsmc_input and pid against the independent continuous python-control model of
``tests/roll_loop_reference.py``.

Compiles: one analysis kernel per law for a delay grid shared by the margin tests (max_delay
0.3 s, 61 delays in one batch), one for the ideal PID, three full-matrix kernels on small
configs (pid, mfsmc_state, smc) and one 16 s flight. Each analysis call then takes a second or
two; the compiles take most of the time.
"""

from __future__ import annotations

import math
from functools import cache

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.linalg import expm

import mfsmc_jax as mj
from mfsmc_jax import controllers
from mfsmc_jax.analysis import linear
from mfsmc_jax.analysis.linear import state
from mfsmc_jax.config import sweep as sweep_config
from mfsmc_jax.controllers.pid_design import pole_placement_pid
from mfsmc_jax.flight import closed_loop, estimator
from mfsmc_jax.params import DelayParams

pytestmark = pytest.mark.slow  # compiles several big kernels (see pyproject's markers)

GRID = np.round(np.arange(0.0, 0.3 + 1e-9, 0.005), 4)  # input delays [s] of the shared grid
GRID_MAX_DELAY = 0.3


def _batch(p: mj.Params, n: int) -> mj.Params:
    return jax.tree.map(lambda v: np.full((n,), v, np.float32), p)


@cache
def _grid(law: str) -> dict[str, np.ndarray]:
    """analyse() over GRID for one law (default params, lam = 1), one compile per law."""
    pb = mj.replace_path(_batch(mj.default_params(), len(GRID)), "delay.input", GRID.astype(np.float32))
    return linear.analyse(pb, mj.SimConfig(controller=law, max_delay=GRID_MAX_DELAY))


def _crossing(growth: np.ndarray) -> float:
    """First delay of GRID where growth turns >= 0, linearly interpolated [s]."""
    k = int(np.argmax(growth >= 0.0))
    assert k > 0 and growth[k] >= 0.0, "no crossing on the grid"
    g0, g1 = growth[k - 1], growth[k]
    return float(GRID[k - 1] + (GRID[k] - GRID[k - 1]) * (-g0) / (g1 - g0))


def _idx(lay: linear.Layout, label: str) -> int:
    return lay.labels.index(label)


# --------------------------------------------------------------------------------------------
# Building blocks without the loop


def test_sensor_period_from_exact_ratios():
    assert linear.sensor_period([200.0, 200.0, 200.0, 25.0], 400.0) == 16
    assert linear.sensor_period([400.0, 1000.0], 400.0) == 1  # every tick
    assert linear.sensor_period([200.0, 30.0], 400.0) == 40  # lcm(2, 40)
    assert linear.sensor_period([np.float32(33.3)], 333.0) == 10  # 333/10 as written
    with pytest.raises(ValueError, match="400 ticks"):
        linear.sensor_period([33.3], 400.0)  # 333/4000


def test_stand_in_recursion_is_smd_step_and_chains_the_amplitudes(x64):
    rng = np.random.default_rng(3)
    for order in (1, 2, 3):
        z = tuple(jnp.asarray(v) for v in rng.normal(size=order + 1))
        f, L, dt = jnp.asarray(0.3), 5.0, 0.0025
        exact = linear.recursive_smd_step(z, f, L, dt, lambda e, p, i: jnp.sign(e) * jnp.abs(e) ** p)
        ref = estimator.smd_step(z, f, L, dt)
        np.testing.assert_allclose(np.array(exact), np.array(ref), rtol=1e-14, atol=1e-14)
        # the error of level i is minus the correction of level i-1 (the amplitude chain)
        seen = []

        def record(e, p, i, seen=seen):
            seen.append((i, e, jnp.sign(e) * jnp.abs(e) ** p))
            return seen[-1][2]

        linear.recursive_smd_step(z, f, L, dt, record)
        for (i, e, _), (_, _, sp_prev) in zip(seen[1:], seen[:-1]):
            n = order
            lam = estimator.LEVANT_GAINS[n - i + 1]
            correction_prev = -lam * L ** (1.0 / (n - i + 2)) * sp_prev
            assert float(e) == pytest.approx(-float(correction_prev), rel=1e-12)
    # the describing function: first harmonic of |A sin|^p sign over A, and the chain
    th = np.linspace(0.0, 2 * np.pi, 200001)
    for p, A in ((2 / 3, 0.004), (0.5, 0.09), (0.0, 1.0)):
        b1 = np.trapezoid(np.abs(A * np.sin(th)) ** p * np.sign(np.sin(th)) * np.sin(th), th) / np.pi
        assert linear.df_gain(p, A) == pytest.approx(b1 / A, rel=1e-6)
    assert linear.df_gain(0.0, 2.0) == pytest.approx(4 / (np.pi * 2.0))
    a = linear.df_amplitudes(2, 5.0, 0.004)
    assert a[1] == pytest.approx(2.0 * 5.0 ** (1 / 3) * 0.004 ** (2 / 3))
    assert a[2] == pytest.approx(1.5 * 5.0**0.5 * a[1] ** 0.5)


def test_the_laws_tags_cover_their_carry_by_path():
    """SUPPORTED is the laws that declare tags; every leaf of each one's carry lies under a tagged
    path, and a leaf the tags miss is named."""
    from mfsmc_jax.controllers.plugins import SHIPPED as shipped

    assert linear.SUPPORTED == tuple(n for n in shipped if controllers.LAWS[n].linear is not None)
    assert "hosm" not in linear.SUPPORTED and controllers.get("hosm").not_linear
    for law in linear.SUPPORTED:
        cfg = mj.SimConfig(controller=law, max_delay=0.01)
        lay = linear.layout(cfg)
        carry = closed_loop.initial_carry(mj.default_params(), cfg)
        state.check_covered(carry, lay)
        with pytest.raises(ValueError, match=r"leaf 'ctrl\[0\]\..* has no tag"):
            state.check_covered(carry._replace(ctrl=(carry.ctrl, jnp.zeros(()))), lay)
        assert len(set(lay.labels)) == lay.size
        assert [lay.labels[s.start] for s in lay.slices] == [
            "plant.z",
            "plant.phi",
            "plant.theta",
            "plant.psi",
        ]


def test_hosm_is_refused_with_the_reason():
    cfg = mj.SimConfig(controller="hosm")
    with pytest.raises(ValueError, match="hosm.*not differentiable"):
        linear.analyse(mj.default_params(), cfg, batched=False)
    with pytest.raises(ValueError, match="hosm"):
        linear.layout(cfg)


# --------------------------------------------------------------------------------------------
# 1. Trim, structure, the obstacle


@pytest.fixture(scope="module")
def full_pid():
    """pid, default config: the default trim and one that needs Newton (true mass +10%)."""
    pb = mj.replace_path(_batch(mj.default_params(), 2), "plant.mass_scale", np.array([1.0, 1.1], np.float32))
    return linear.monodromy(pb, mj.SimConfig(controller="pid"))


@pytest.fixture(scope="module")
def full_mfsmc():
    """mfsmc_state, max_delay 0.1 s: at 3 ms and at 60 ms (24 whole ticks > P: the delay line's
    unit-column structure is used)."""
    pb = mj.replace_path(_batch(mj.default_params(), 2), "delay.input", np.array([0.003, 0.06], np.float32))
    return linear.monodromy(pb, mj.SimConfig(controller="mfsmc_state", max_delay=0.1))


def test_trim_residual_and_finite_structured_jacobian(full_pid, full_mfsmc):
    for m in (full_pid, full_mfsmc):
        assert m.period == 16
        assert np.all(m.residual < 1e-12)
        assert np.all(np.isfinite(m.J))
        np.testing.assert_array_equal(m.J, m.J_dense)  # unit columns of unread rows: exact
        ch = m.layout.channels
        cross = ch[:, None] != ch[None, :]
        assert np.max(np.abs(m.J[:, cross])) <= 1e-12 * np.max(np.abs(m.J))
    # the default trims are bit-exact fixed points of the real map too
    assert full_pid.residual_real[0] == 0.0 and np.all(full_mfsmc.residual_real == 0.0)
    # Newton found the heavier vehicle's trim: hover thrust 1.1 m g, altitude on the reference
    lay, x = full_pid.layout, full_pid.x
    mg = 0.429 * 9.81
    assert x[1, _idx(lay, "plant.U1")] == pytest.approx(1.1 * mg, rel=1e-6)  # float32 inputs
    assert x[1, _idx(lay, "ctrl.z.integral")] == pytest.approx(x[1, _idx(lay, "plant.U1")], rel=1e-12)
    assert x[1, _idx(lay, "plant.z")] == pytest.approx(1.0, abs=1e-12)


def test_plain_jacobian_is_nonfinite_from_the_differentiator(full_pid, full_mfsmc):
    """The obstacle: the real differentiator at zero error (pid: only its own rows; the sliding
    laws read zd, zdd, and the NaN spreads, partly to other channels through NaN * 0)."""
    lay = full_pid.layout
    bad_rows = {lay.labels[i] for i in np.nonzero(~np.isfinite(full_pid.J_plain[0]).all(1))[0]}
    assert bad_rows == {"est.smd[0]", "est.smd[1]"}
    other = np.array([not lab.startswith("est.smd") for lab in lay.labels])
    np.testing.assert_array_equal(full_pid.J_plain[0][other], full_pid.J[0][other])
    rows = ~np.isfinite(full_mfsmc.J_plain[0]).all(axis=1)
    lay = full_mfsmc.layout
    bad = {lay.labels[i] for i in np.nonzero(rows)[0]}
    assert {"est.smd[0]", "est.smd[1]", "plant.zd", "ctrl.act.now.U1"} <= bad
    print(
        f"mfsmc_state plain Jacobian: {int((~np.isfinite(full_mfsmc.J_plain[0])).sum())} of "
        f"{full_mfsmc.J_plain[0].size} entries non-finite"
    )


def test_smc_trim_offset_and_its_frozen_actuator_model():
    """smc: the altitude trim sits (1 - sqrt(1 - unc^2)) g / lam^2 above the reference, its
    unused actuator model is removed as frozen (exact eigenvalue 1), no neutral loop mode."""
    p = mj.default_params()
    lin = linear.linearise(p, mj.SimConfig(controller="smc"), batched=False)
    offset = (1 - math.sqrt(1 - 0.2**2)) * 9.81 / 1.0**2
    assert lin.x[0, _idx(lin.layout, "plant.z")] - 1.0 == pytest.approx(offset, rel=1e-6)
    assert lin.residual[0] < 1e-12
    modes = lin.modes(0)
    assert "ctrl.act.now.U1" in modes[0].frozen_labels
    for cm in modes:
        assert np.all(np.abs(np.abs(cm.loop) - 1.0) > 1e-6)  # no neutral loop mode
        assert np.all(np.abs(cm.rest) < 1.0)  # what is left outside the loop decays


# --------------------------------------------------------------------------------------------
# 2. Known answer: the PID's pole placement under ideal conditions


def _pid_discrete_poles(p: mj.Params, dt: float) -> np.ndarray:
    """Poles z of the roll loop built by hand: the plant phi'' = U2/Ix behind the rotor lag,
    exactly discretised with the command held over each period (no delay), and the PID of
    controllers/pid.py on the true angle."""
    Ix, tau = p.plant.Ix * p.plant.inertia_scale, p.actuator.tau
    g = p.pid.phi
    A = np.array([[0, 1, 0], [0, 0, 1 / Ix], [0, 0, -1 / tau]])
    B = np.array([[0], [0], [1 / tau]])
    M = expm(np.block([[A, B], [np.zeros((1, 4))]]) * dt)
    Ad, Bd = M[:3, :3], M[:3, 3:]
    a, c = g.tau_d / (g.tau_d + dt), 1.0 / (g.tau_d + dt)
    # state (phi, phid, U2, I, D_prev, y_prev); D_k = a D_prev + c (phi - y_prev)
    D = np.array([c, 0, 0, 0, a, -c])
    u = np.array([-g.kp, 0, 0, 1.0, 0, 0]) - g.kd * D
    Acl = np.zeros((6, 6))
    Acl[:3] = np.hstack([Ad, np.zeros((3, 3))]) + Bd @ u[None, :]
    Acl[3] = [-g.ki * dt, 0, 0, 1, 0, 0]
    Acl[4] = D
    Acl[5] = [1, 0, 0, 0, 0, 0]
    return np.linalg.eigvals(Acl)


def test_pid_attitude_poles_are_the_pole_placement():
    """feedback = true, no delay, plant lag = the model's (0.3 s), tau_d = 1 ms: the roll
    loop's monodromy eigenvalues are z^P of the discrete pole placement; the four design
    poles (-1/(4 tau) = -0.833/s, fourfold) split under the discretisation's small extra lag,
    as a fourfold root does (eps^(1/4)), but their centroid stays."""
    p = mj.default_params()
    p = p._replace(
        actuator=p.actuator._replace(tau=p.model.tau),
        delay=DelayParams(0.0),
        pid=pole_placement_pid(p.model, tau_d=1e-3),
    )
    cfg = mj.SimConfig(controller="pid", feedback="true", max_delay=0.0)
    modes = linear.modes(p, cfg)
    cols = linear.analyse(p, cfg, batched=False)
    P, dt = 16, cfg.dt
    z = _pid_discrete_poles(p, dt)
    mu_ref = np.sort_complex(z**P)
    roll = modes[1]
    assert set(roll.loop_labels) == {
        "plant.phi",
        "plant.phid",
        "plant.U2",
        "ctrl.phi.integral",
        "ctrl.phi.deriv",
        "ctrl.phi.y_prev",
    }
    np.testing.assert_allclose(np.sort_complex(roll.loop), mu_ref, rtol=0, atol=1e-9)
    s = np.log(roll.loop.astype(complex)) / (P * dt)
    slow = s[np.argsort(-s.real)][:4]
    design = -1.0 / (4.0 * p.model.tau)
    assert np.mean(slow.real) == pytest.approx(design, rel=0.02)
    assert cols["lin_growth_att"] == pytest.approx(np.max(slow.real), rel=1e-9)
    assert cols["lin_growth_att"] == pytest.approx(design, rel=0.3)  # the split: -0.64 vs -0.83
    assert cols["lin_growth_att"].shape == ()  # batched=False: one flight, 0-d columns
    assert jnp.zeros(()).dtype == jnp.float32  # float64 only inside the analysis
    print(f"PID ideal: design {design:.4f}/s fourfold; loop poles {np.round(slow, 4)}")


# --------------------------------------------------------------------------------------------
# 3-4. The mfsmc_state roll mode against the delay, and against a flight


def test_mfsmc_state_roll_mode_crosses_between_019_and_021():
    g = _grid("mfsmc_state")
    i19, i21 = int(np.argmin(np.abs(GRID - 0.19))), int(np.argmin(np.abs(GRID - 0.21)))
    assert g["lin_growth_att"][i19] < 0.0 < g["lin_growth_att"][i21]
    d = _crossing(g["lin_growth_att"])
    assert 0.19 < d < 0.21
    for i in (i19, i21):
        assert g["lin_freq_att"][i] == pytest.approx(0.68, rel=0.2)
    assert np.all(g["lin_coupling"] == 0.0) and np.all(g["lin_residual"] < 1e-12)
    # the stand-in altitude loop of the sliding law loses its margin much earlier
    assert _crossing(g["lin_growth_z"]) < 0.1
    print(f"mfsmc_state: attitude margin {d:.4f} s at {g['lin_freq_att'][i21]:.3f} Hz")


def _envelope_growth(t: np.ndarray, e: np.ndarray, t0: float, t1: float) -> float:
    a = np.abs(e)
    i = np.nonzero((a[1:-1] > a[:-2]) & (a[1:-1] >= a[2:]))[0] + 1
    i = i[(t[i] >= t0) & (t[i] <= t1)]
    assert len(i) >= 8
    return float(np.polyfit(t[i], np.log(a[i]), 1)[0])


def test_linear_growth_matches_a_noise_free_flight():
    """0.21 s: the roll mode grows at ~0.16/s; a noise-free hover from a 0.05 rad roll offset
    grows the same (envelope of the true roll error, fitted from 5 s on, after the stable modes'
    transient). At 0.25 s the altitude loop takes the flight down at ~10 s, so not there."""
    d = 0.21
    p = mj.default_params()
    p = p._replace(
        trajectory=mj.hover_trajectory(1.0),
        sensors=p.sensors._replace(noise_scale=0.0, gyro_bias_scale=0.0),
        delay=DelayParams(d),
        initial=p.initial._replace(phi=0.05),
    )
    cfg = mj.SimConfig(controller="mfsmc_state", max_delay=GRID_MAX_DELAY, duration=16.0)
    res = mj.simulate_jit(p, jax.random.PRNGKey(0), cfg, trace_every=4)
    cols = mj.trace_columns(res.trace)
    assert not bool(res.metrics.diverged)
    flown = _envelope_growth(np.asarray(cols["t"]), np.asarray(cols["phi"]), 5.0, 16.0)
    lin = _grid("mfsmc_state")["lin_growth_att"][int(np.argmin(np.abs(GRID - d)))]
    print(f"delay {d} s: linear growth {lin:.4f}/s, flight {flown:.4f}/s")
    # measured 0.1590 against 0.1639 /s, 3.0% lower; docs/results.md says so and that this allows 5%
    assert flown == pytest.approx(lin, rel=0.05)


# --------------------------------------------------------------------------------------------
# 5. Delay margins against the independent continuous model


@pytest.mark.parametrize("law", ["mfsmc_state", "mfsmc_input", "pid"])
def test_delay_margin_agrees_with_the_python_control_reference(law, roll_reference):
    """The simulator's loop has about one control period (2.5 ms) of extra effective delay
    (command and sensor holds) that the continuous model lacks, so the Jacobian's margin comes
    out lower by 2.5 ms: checked one-sided, 1.5-3.5 ms lower (docs/results.md: 2.3-2.7 ms)."""
    d_ref = roll_reference.delay_margin(law, lam=1.0, hi=0.5)
    d_lin = _crossing(_grid(law)["lin_growth_att"])
    print(f"{law}: Jacobian margin {d_lin:.4f} s, python-control {d_ref:.4f} s")
    assert 0.0015 <= d_ref - d_lin <= 0.0035


def test_sweep_validation_knows_the_laws_the_analysis_serves():
    """What config validation allows (config.sweep.linearisable(): the laws with linear tags) is
    linear.SUPPORTED among the shipped laws (plugin laws with tags: tests/test_plugins.py)."""
    from mfsmc_jax.controllers.plugins import SHIPPED

    assert tuple(n for n in sweep_config.linearisable() if n in SHIPPED) == linear.SUPPORTED
