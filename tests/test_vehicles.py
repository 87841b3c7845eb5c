"""Vehicles as data (issue 35): the vehicle files, the scenario's vehicle key, its rules, the
static sensor options, and the stored flights of every shipped vehicle
(``benchmarks/vehicles_fly.py``). Cheap: no flight is compiled here."""

from __future__ import annotations

import fnmatch
import json
import math
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

from mfsmc_jax.cli import main
from mfsmc_jax.config import ConfigError, load_scenario, scenario_dict
from mfsmc_jax.config.scenario import model_errors, scenario_from_table
from mfsmc_jax.controllers.pid_design import design_margins
from mfsmc_jax.flight import estimator, sensors
from mfsmc_jax.flight.plant import PlantState
from mfsmc_jax.params import SimConfig, default_params, leaf_paths
from mfsmc_jax.vehicles import load_vehicle, pid_targets, shipped, vehicle_names, vehicle_scenario

ROOT = Path(__file__).resolve().parents[1]
STORED = ROOT / "benchmarks" / "vehicles_fly.json"
OTHERS = ("crazyflie2", "hummingbird")


def test_the_three_vehicles_ship_and_ardrone2_is_the_default():
    assert set(shipped()) >= {"ardrone2", "crazyflie2", "hummingbird"}
    assert vehicle_names()[0] == "ardrone2"


@pytest.mark.parametrize("table", [{}, {"vehicle": "ardrone2"}])
def test_ardrone2_is_the_package_defaults_bit_for_bit(table):
    params, config = scenario_from_table(table)
    assert params == default_params() and config == SimConfig()
    assert config.vehicle == "ardrone2"
    layout = scenario_dict(params, config)  # the layout (and digests) of the previous release
    assert not {"vehicle", "yaw_sensor", "altitude_sensor"} & set(layout)


def test_the_vehicle_label_shares_compiled_kernels():
    a, b = SimConfig(), SimConfig(vehicle="crazyflie2")
    assert a == b and hash(a) == hash(b)


@pytest.mark.parametrize("name", vehicle_names())
def test_every_constant_a_vehicle_writes_has_a_source(name):
    v = load_vehicle(name)
    written = [p for p in leaf_paths(default_params()) if _written(v.fragment, p)]
    assert written
    for path in written:
        if path.startswith("pid.") and not path.startswith("pid.targets"):
            path = "pid"
        assert any(fnmatch.fnmatchcase(path, k) or path.startswith(k + ".") for k in v.sources), path


def _written(fragment, path):
    node = fragment
    for name in path.split("."):
        if not isinstance(node, dict) or name not in node:
            return False
        node = node[name]
    return True


@pytest.mark.parametrize("name", OTHERS)
def test_a_vehicle_sets_plant_sensors_limits_and_the_model_follows(name):
    params, config = vehicle_scenario(name)
    v = load_vehicle(name)
    assert params.plant.mass == v.fragment["plant"]["mass"]
    m = params.model
    assert (m.mass, m.Ix, m.Iy, m.Iz) == (
        params.plant.mass,
        params.plant.Ix,
        params.plant.Iy,
        params.plant.Iz,
    )
    assert params.metrics.z_error_limit == 1.0
    assert model_errors(params) == []
    assert params.plant.mass * params.plant.g < 4 * params.plant.t_max
    assert scenario_dict(params, config)["vehicle"] == name
    again = scenario_from_table(scenario_dict(params, config))  # a manifest's scenario re-loads to it
    assert again == (params, config) and again[1].vehicle == name


def test_the_sensor_sets():
    assert vehicle_scenario("crazyflie2")[1].yaw_sensor == "gyro"
    assert vehicle_scenario("hummingbird")[1].altitude_sensor == "barometer"
    assert (SimConfig().yaw_sensor, SimConfig().altitude_sensor) == ("magnetometer", "range")


def test_the_scenario_writes_over_the_vehicle_and_the_model_follows_the_plant():
    params, _ = scenario_from_table({"vehicle": "crazyflie2", "plant": {"mass": 0.035}})
    assert params.plant.mass == 0.035 and params.model.mass == 0.035
    params, _ = load_scenario(None, ["vehicle=crazyflie2", "model.mass=0.04"])
    assert params.model.mass == 0.04 and params.plant.mass == 0.03
    params, _ = load_scenario(None, ["plant.mass=0.5"])  # no vehicle key: the same rule
    assert params.model.mass == 0.5


def test_a_nominal_model_far_off_the_plant_warns(capsys):
    load_scenario(None, ["vehicle=crazyflie2", "model.mass=0.429", "model.Ix=2.2e-3"])
    err = capsys.readouterr().err
    assert "warning: model.mass = 0.429" in err and "14.3x" in err and "warning: model.Ix" in err
    load_scenario(None, ["vehicle=crazyflie2"])
    assert capsys.readouterr().err == ""


def test_a_vehicle_that_cannot_hover_is_an_error(capsys):
    with pytest.raises(
        ConfigError, match=r"plant.mass = 0.03: the vehicle cannot hover.*allowed: m g < 4 t_max"
    ):
        load_scenario(None, ["vehicle=crazyflie2", "plant.t_max=0.07"])
    assert main(["simulate", "--set", "vehicle=ardrone2", "--set", "plant.mass=1.0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert (
        len(err) == 1
        and err[0].startswith("error: ")
        and "plant.mass = 1" in err[0]
        and "0.9786 kg" in err[0]
    )
    load_scenario(None, ["plant.mass=1.0"])  # no vehicle key: the previous release's scenario, a warning
    assert capsys.readouterr().err.startswith("warning: plant.mass = 1.0: the vehicle cannot hover")


@pytest.mark.parametrize(
    "sets, words",
    [
        (
            ["vehicle=crazyfly2"],
            ['vehicle = "crazyfly2"', "did you mean 'crazyflie2'", "ardrone2, crazyflie2"],
        ),
        (["vehicle=nowhere.toml"], ["nowhere.toml", "vehicle file not found"]),
        (["pid.targets.phase_margin=95"], ["pid.targets.phase_margin = 95", "(0, 90]"]),
        (["pid.targets.pm=45"], ["pid.targets.pm", "phase_margin"]),
        (["yaw_sensor=compass"], ['yaw_sensor = "compass"', "magnetometer, gyro"]),
    ],
)
def test_bad_vehicle_keys_name_the_key_value_and_what_is_allowed(sets, words):
    with pytest.raises(ConfigError) as e:
        load_scenario(None, sets)
    for w in words:
        assert w in str(e.value), (w, str(e.value))


def test_a_vehicle_file_of_ones_own(tmp_path):
    own = tmp_path / "mine.toml"
    own.write_text(
        '[vehicle]\nname = "mine"\n[vehicle.sources]\n"plant.mass" = "my scale"\n[plant]\nmass = 0.5\n'
    )
    params, config = load_scenario(None, [f"vehicle={own}"])
    assert params.plant.mass == 0.5 and params.model.mass == 0.5 and config.vehicle == str(own)
    own.write_text('[vehicle]\nname = "mine"\n[plant]\nmas = 0.5\n')
    with pytest.raises(ConfigError, match="mine.toml: plant.mas"):
        load_scenario(None, [f"vehicle={own}"])
    own.write_text('controller = "pid"\n[vehicle]\nname = "mine"\n')
    with pytest.raises(ConfigError, match="controller is a scenario key"):
        load_scenario(None, [f"vehicle={own}"])


@pytest.mark.parametrize("name", vehicle_names())
def test_the_stored_pid_gains_meet_the_vehicles_design_targets(name):
    params, config = vehicle_scenario(name)
    targets = {"phase_margin": 45.0, "gain_margin_db": 6.0, "max_time_constant": 5.0}
    targets |= pid_targets(load_vehicle(name))
    for ch, m in design_margins(params, control_rate=config.control_rate).items():
        assert m.stable, ch
        assert m.phase_margin >= targets["phase_margin"] - 1e-6, (ch, m)
        assert min(m.gain_margin_db, m.gain_margin_low_db) >= targets["gain_margin_db"], (ch, m)
        assert m.slowest_time_constant <= targets["max_time_constant"], (ch, m)


def test_a_scenarios_targets_reach_the_loop_shaped_design(monkeypatch):
    """The wiring only (the design itself is test_pid_design's): a named design gets the
    vehicle's targets with the scenario's written over them; pole placement gets none."""
    from mfsmc_jax.controllers import pid_design

    seen = {}

    def fake(params, **options):
        seen.update(options)
        return params.pid

    monkeypatch.setattr(pid_design, "loop_shaped_pid", fake)
    load_scenario(None, ["vehicle=crazyflie2", "pid.design=loop_shaped", "pid.targets.phase_margin=50"])
    assert seen == {
        "control_rate": 400.0,
        "phase_margin": 50.0,
        "gain_margin_db": 6.0,
        "max_time_constant": 10.2,
    }
    seen.clear()
    load_scenario(None, ["vehicle=crazyflie2", "pid.design=pole_placement"])
    assert seen == {}


def test_the_targets_rule_for_the_slowest_pole():
    """max_time_constant = max(5 s, 1.25 x 2 m / kt): above the estimator's drag zeros (2 m / kt)."""
    for name in OTHERS:
        p = vehicle_scenario(name)[0].plant
        rule = max(5.0, 1.25 * 2 * p.mass / p.kt)
        assert pid_targets(load_vehicle(name))["max_time_constant"] == pytest.approx(rule, abs=0.05)


def test_the_differentiator_bound_rule():
    """smd_L = 5 m/s^3 x (0.25 s / actuator.tau): the AR.Drone's bound, scaled with the rotor lag."""
    for name in vehicle_names():
        params = vehicle_scenario(name)[0]
        assert params.estimator.smd_L == pytest.approx(5.0 * 0.25 / params.actuator.tau, rel=1e-3)


def test_yaw_from_the_gyro_integrates_and_the_barometer_reads_z():
    params = default_params()
    s = PlantState(*([jnp.float32(0.0)] * 16))._replace(z=jnp.float32(1.0), phi=jnp.float32(0.3))
    assert float(sensors.ideal(s, params.plant, params.sensors).sonar) == pytest.approx(
        1 / math.cos(0.3), 1e-6
    )
    baro = sensors.ideal(s, params.plant, params.sensors, altitude_sensor="barometer")
    assert float(baro.sonar) == 1.0
    config = SimConfig(yaw_sensor="gyro")
    m = sensors.ideal(s, params.plant, params.sensors)
    st = estimator.init(estimator.EstimatorStart(s, m), params, config)
    psi, rates = 0.0, np.array([0.2, -0.1, 0.05, 0.3])
    for r in rates:  # the magnetometer says 5 rad: without one, the estimate never reads it
        est, st = estimator.step(
            st, m._replace(gyro_psi=jnp.float32(r), mag_psi=jnp.float32(5.0)), params, config
        )
        psi += config.dt * r
        assert float(est.psi) == pytest.approx(psi, abs=1e-7)


def test_the_vehicles_command_lists_them_with_sources(capsys):
    assert main(["vehicles"]) == 0
    out = capsys.readouterr().out
    for name in vehicle_names():
        assert name in out
    assert "RotorPy 3.0.0 rotorpy/vehicles/crazyflie_params.py" in out and "4 t_max / (m g)" in out


# --------------------------------------------------------------------------------------------
# The stored flights (benchmarks/vehicles_fly.py)


@pytest.fixture(scope="module")
def stored():
    return json.loads(STORED.read_text())


def test_stored_design_meets_targets_and_regenerates_the_files_gains(stored):
    for name in vehicle_names():
        row = stored["design"][name]
        assert row["meets_targets"] and row["stored_gains_regenerate"], name
        params, _ = vehicle_scenario(name)
        assert row["pid"]["phi"]["kp"] == params.pid.phi.kp  # the file's gains are the ones flown


# (vehicle, law, flight) that do not pass the stored rule, each explained in docs/vehicles.md.
HB = "the Hummingbird's model-free laws fall in every seed"
CF = "rare altitude bursts of the Crazyflie's model-free laws"
KNOWN_FAILURES: dict[tuple[str, str, str], str] = {
    (vehicle, law, flight): why
    for vehicle, why in (("hummingbird", HB), ("crazyflie2", CF))
    for law in ("mfsmc_input", "mfsmc_state")
    for flight in ("hover", "default")
}


def test_the_diagnosis_of_the_failures_is_stored(stored):
    """docs/vehicles.md §6: the Hummingbird flies mfsmc_state with the AR.Drone's rotor lag and
    altitude noise together, not with either alone; without noise the Crazyflie's bursts vanish."""
    hb = stored["diagnosis"]["hummingbird mfsmc_state hover"]
    assert hb["as shipped (L 250)"]["diverged"] == hb["as shipped (L 250)"]["seeds"]
    assert hb["rotors 0.25/0.3, L 5"]["diverged"] > 0 and hb["baro sigma 4 mm"]["diverged"] > 0
    assert hb["rotors 0.25/0.3, L 5, 4 mm"]["diverged"] == 0
    cf = stored["diagnosis"]["crazyflie2 mfsmc_input default"]
    assert cf["as shipped (L 17.4)"]["diverged"] > 0 and cf["noise off"]["diverged"] == 0


def test_every_vehicle_flies_every_law_over_16_seeds(stored):
    assert stored["seeds"] == 16
    failed = set()
    for law, by_flight in stored["runs"].items():
        for flight, rows in by_flight.items():
            for name in vehicle_names():
                if not rows[name]["passes"]:
                    failed.add((name, law, flight))
    assert failed == set(KNOWN_FAILURES)
    docs = (ROOT / "docs" / "vehicles.md").read_text()
    for key, why in KNOWN_FAILURES.items():
        assert why in docs, key
