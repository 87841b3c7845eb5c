"""The exact rigid body (``SimConfig.kinematics = "rigid_body"``, plant.py, docs/model.md §1.1)
against an independent scipy integration and against RotorPy's ``Multirotor``.

Manoeuvres, vehicles and the three integrations: ``tests/rigid_body_reference.py``. Pass rules,
fixed before the first run:

* ``rigid_body`` against the scipy rotation-matrix integration and against RotorPy: every one of
  the 12 states (x y z, their rates, phi theta psi, p q r) within ``TOL`` = 1e-8 (m, m/s, rad,
  rad/s) over the whole flight, for every manoeuvre and vehicle. Why 1e-8: what is left is RK4's
  truncation at 400 Hz (local error ``h^5`` times the fifth derivative, about 1e-13 per step at
  these rates of about 1 rad/s) over 400-600 steps, in float64, and the references' own
  tolerances (rtol 1e-12 and 1e-11); 1e-8 leaves room for the constants. Measured: at most 2e-11
  (benchmarks/rigid_body.json; 0.35 rad combined manoeuvres).
* ``euler_rates`` (the paper's model) on single-axis steps: the same ODE as the rigid body (one
  rotation axis, Euler rates are body rates), so within ``TOL`` too; on the combined manoeuvres
  NOT: some angle off by more than 1% of its response (measured 5-6% at 0.1 rad, 18-25% at
  0.35 rad).
* The gyro of the rigid body reads the body angular velocity ``R^T R'`` (a finite difference of
  the rotation matrix, in NumPy) to 1e-9 rad/s; in the closed loop, with noise and biases off,
  the estimator's rates (the gyro's) are the body rates of the true state to float32 round-off.
"""

from __future__ import annotations

import math

import jax
import numpy as np
import pytest
import rigid_body_reference as rb
from scipy.spatial.transform import Rotation

import mfsmc_jax as mj
from mfsmc_jax.config import ConfigError, scenario_dict, scenario_from_table
from mfsmc_jax.flight import closed_loop, plant, sensors
from mfsmc_jax.flight.plant import PlantState
from mfsmc_jax.params import QuadParams, SensorParams

TOL = 1e-8


@pytest.fixture(scope="module")
def vehicles():
    return rb.vehicles()


def _flights(vehicle, name, vehicles):
    p, qp = vehicles[vehicle]
    T = rb.thrust_schedule(rb.MANOEUVRES[name], p)
    return T, p, qp


@pytest.mark.parametrize("vehicle", ["ardrone2", "crazyflie", "hummingbird"])
@pytest.mark.parametrize("name", list(rb.MANOEUVRES))
def test_rigid_body_matches_scipy_and_rotorpy(vehicle, name, vehicles):
    T, p, qp = _flights(vehicle, name, vehicles)
    got = rb.ours(T, p, "rigid_body")
    for ref_name, ref in (("scipy", rb.scipy_rigid_body(T, qp)), ("RotorPy", rb.rotorpy_flight(T, qp))):
        err = rb.max_errors(got, ref)
        worst = max(err, key=err.__getitem__)
        assert err[worst] <= TOL, f"{vehicle} {name} against {ref_name}: {worst} off by {err[worst]:.2e}"
    if name == "combined_0.35":  # the manoeuvre did what it says: each angle near 0.35 rad
        size = rb.response_sizes(got)
        assert all(0.25 < size[k] < 0.5 for k in ("phi", "theta", "psi"))


@pytest.mark.parametrize("name", list(rb.MANOEUVRES))
def test_euler_rate_model_equals_the_rigid_body_on_one_axis_only(name, vehicles):
    T, p, qp = _flights("ardrone2", name, vehicles)
    ref = rb.scipy_rigid_body(T, qp)
    err = rb.max_errors(rb.ours(T, p, "euler_rates"), ref)
    if name.endswith("_step"):
        assert max(err.values()) <= TOL
    else:
        size = rb.response_sizes(ref)
        assert max(err[k] / size[k] for k in ("phi", "theta", "psi")) > 0.01


def test_mapping_of_rotorpy_parameters(vehicles):
    """from_rotorpy inverts to_rotorpy on our constants, and refuses what our plant cannot be."""
    from rotorpy.vehicles.crazyflie_params import quad_params as crazyflie

    p = QuadParams()
    back = rb.from_rotorpy(rb.to_rotorpy(p, 0.25))
    for key in ("mass", "Ix", "Iy", "Iz", "arm", "cf", "ct", "t_max", "g"):
        assert back[f"plant.{key}"] == pytest.approx(getattr(p, key), rel=1e-12)
    assert back["actuator.tau"] == 0.25
    cf = rb.from_rotorpy(crazyflie)
    hover = math.sqrt(0.03 * 9.81 / (4 * 2.3e-8))
    assert cf["plant.kt"] == pytest.approx(4 * 10.2506e-07 * hover) and cf["plant.kt_axial"] < 0
    with pytest.raises(ValueError, match="rotor_directions"):
        rb.from_rotorpy({**crazyflie, "rotor_directions": np.array([-1, 1, -1, 1])})
    with pytest.raises(ValueError, match="Ixy"):
        rb.from_rotorpy({**crazyflie, "Ixy": 1e-7})


def _rotation(phi, theta, psi):
    return Rotation.from_euler("ZYX", [psi, theta, phi]).as_matrix()


def test_gyro_reads_the_body_rates():
    """At a tilted, turning state the rigid body's gyro is ``R^T R'`` (central difference); the
    paper's model's gyro is the Euler rates, as before."""
    eta = np.array([0.3, -0.4, 1.1])
    rates = np.array([0.7, -0.5, 0.9])
    h = 1e-6
    dR = (_rotation(*(eta + h * rates)) - _rotation(*(eta - h * rates))) / (2 * h)
    W = _rotation(*eta).T @ dR
    want = np.array([W[2, 1], W[0, 2], W[1, 0]])
    with jax.enable_x64(True):
        s = PlantState(*(np.float64(v) for v in (0, 0, 1, *eta, 0, 0, 0, *rates, 1, 1, 1, 1)))
        sp = SensorParams(gyro_bias_scale=0.0)
        p = QuadParams()
        rigid = sensors.ideal(s, p, sp, kinematics="rigid_body")
        paper = sensors.ideal(s, p, sp)
    np.testing.assert_allclose([float(v) for v in rigid[:3]], want, atol=1e-9)
    np.testing.assert_array_equal([float(v) for v in paper[:3]], rates)


def test_closed_loop_gyro_is_the_body_rate():
    """The closed loop wires the option through: with noise and biases off the estimator's rates
    (the held gyro, sampled every second tick at 200 Hz) are the true state's body rates, tick by
    tick (``closed_loop.make_tick``, the simulator's tick)."""
    params = mj.default_params()
    params = params._replace(
        sensors=params.sensors._replace(noise_scale=0.0, gyro_bias_scale=0.0),
        initial=params.initial._replace(phi=0.2, theta=-0.15, psid=0.5),
    )
    cfg = mj.SimConfig(duration=1.0, kinematics="rigid_body")
    tick = closed_loop.make_tick(params, jax.random.key(0), cfg)  # run eagerly: no compile
    carry, rows = closed_loop.initial_carry(params, cfg), []
    for k in range(4):
        carry, row = tick(carry, k)
        if k % 2 == 0:  # the gyro's sample ticks
            rows.append(row)
    s = PlantState(*(np.array([float(getattr(r.plant, f)) for r in rows]) for f in PlantState._fields))
    trig = plant.Trig(
        np.sin(s.phi), np.cos(s.phi), np.sin(s.theta), np.cos(s.theta), np.sin(s.psi), np.cos(s.psi)
    )
    want = np.stack(plant.body_rates(s, trig))
    got = np.array([[float(getattr(r.est, f)) for r in rows] for f in ("phid", "thetad", "psid")])
    np.testing.assert_allclose(got, want, atol=1e-5)
    euler = np.stack([s.phid, s.thetad, s.psid])
    assert np.max(np.abs(euler - want)) > 0.05  # the tilted, yawing start makes them differ


def test_kinematics_setting_is_validated_and_kept_out_of_default_layouts():
    params, config = scenario_from_table({"kinematics": "rigid_body"})
    assert config.kinematics == "rigid_body" and scenario_dict(params, config)["kinematics"] == "rigid_body"
    assert "kinematics" not in scenario_dict(*scenario_from_table({}))  # digests of older folders
    with pytest.raises(ConfigError, match=r'kinematics = "quaternion".*allowed: euler_rates, rigid_body'):
        scenario_from_table({"kinematics": "quaternion"})
    with pytest.raises(ValueError, match="kinematics 'quaternion'"):
        plant.check_kinematics("quaternion")


def test_page_names_the_kinematics():
    from mfsmc_jax.outputs.page import _kinematics

    assert _kinematics({}, []).startswith("euler_rates")
    assert _kinematics({"kinematics": "rigid_body"}, []).startswith("rigid_body")
    assert _kinematics({"kinematics": "rigid_body"}, ["kinematics=euler_rates"]).startswith("euler_rates")
    assert _kinematics(None, ['kinematics="rigid_body"']).startswith("rigid_body")


def test_stored_benchmark_meets_the_pass_rule():
    """benchmarks/rigid_body.json (the full table docs/model.md §1.1 quotes): every vehicle and
    manoeuvre, the rigid body within TOL of scipy and RotorPy; the paper's model exact on the
    single-axis steps and off on every combined manoeuvre."""
    import json
    from pathlib import Path

    stored = json.loads((Path(__file__).parents[1] / "benchmarks" / "rigid_body.json").read_text())
    rows = stored["agreement"]
    assert {r["vehicle"] for r in rows} == {"ardrone2", "crazyflie", "hummingbird"}
    assert {r["manoeuvre"] for r in rows} >= set(rb.MANOEUVRES)
    for r in rows:
        assert max(r["rigid_vs_scipy"].values()) <= TOL and max(r["rigid_vs_rotorpy"].values()) <= TOL
        rel = [v for v in r["euler_rates_relative"].values() if v is not None]
        if r["manoeuvre"].endswith("_step"):
            assert max(r["euler_rates_vs_scipy"].values()) <= TOL
        else:
            assert max(rel) > 0.01
