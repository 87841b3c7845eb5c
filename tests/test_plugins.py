"""Plugin control laws (issue 33): loading, gains and their validation, provenance, the example LQR.

The example plugin is flown from a COPY outside the package (tmp_path: by path, and as a module on
the Python path). Its design is checked against python-control (``control.c2d`` and
``control.dlqr`` on the hover linearisation written out here, not the plugin's own matrices).
Compiles: one CLI sweep of two short flights (resumed twice, flying nothing); ``simulate
--compare``, ``margin --linear``, tune, falsify, estimate, sensitivity, ``plot --flights`` and
``--engine dask`` with the plugin were run by hand (CHANGELOG). The Dask worker's import path is checked in a fresh
process without a cluster (the plugin loaded from a task's specs, its gains unpickled).

A sweep folder made by the previous release (main at 45f11c2, ``tests/data/sweep_main_45f11c2``,
a 2-flight pid sweep) pins that a sweep without plugins keeps its digests.
"""

from __future__ import annotations

import hashlib
import pickle
import shutil
import subprocess
import sys
from pathlib import Path

import control
import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest

from mfsmc_jax import cli, controllers
from mfsmc_jax.config import ConfigError, scenario_dict
from mfsmc_jax.config.scenario import scenario_from_table
from mfsmc_jax.config.sweep import sweep_from_manifest, sweep_from_table
from mfsmc_jax.controllers import plugins
from mfsmc_jax.engine import results
from mfsmc_jax.flight.estimator import Estimate
from mfsmc_jax.params import SimConfig, default_params

ROOT = Path(__file__).parents[1]
EXAMPLE = ROOT / "examples" / "plugins" / "lqr.py"
OLD_SWEEP = Path(__file__).parent / "data" / "sweep_main_45f11c2"


@pytest.fixture(scope="module", autouse=True)
def shipped_laws_only_afterwards():
    """Other test modules in this process see the shipped laws only."""
    yield
    plugins.forget_all()


@pytest.fixture(scope="module")
def copy_dir(tmp_path_factory):
    """A copy of the example plugin outside the package, as a user makes it."""
    folder = tmp_path_factory.mktemp("user_laws")
    shutil.copy(EXAMPLE, folder / "lqr_copy.py")
    return folder


@pytest.fixture(scope="module")
def lqr_path(copy_dir):
    return str(copy_dir / "lqr_copy.py")


@pytest.fixture(scope="module")
def lqr(lqr_path):
    plugins.load(lqr_path)
    return controllers.get("lqr")


def one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "\n" not in err and "Traceback" not in err, err
    return err


# --------------------------------------------------------------------------------------------
# Loading and gains


def test_loading_registers_the_law_with_its_gain_group_and_limits(lqr, lqr_path):
    assert lqr.name == "lqr" and lqr.groups[0] == "laws.lqr" and "model" in lqr.groups
    assert lqr.linear is not None
    plugin = plugins.plugin_of("lqr")
    assert plugin is not None and plugin.file == str(Path(lqr_path).resolve())
    assert plugin.sha256 == hashlib.sha256(Path(lqr_path).read_bytes()).hexdigest()
    assert plugin.version == "0.1.0"
    assert plugins.load(lqr_path) is plugin  # once per process


def test_scenario_gains_live_in_params_laws_and_are_validated(lqr_path, lqr):
    table = {"plugins": [lqr_path], "controller": "lqr", "laws": {"lqr": {"q_z": 2}}}
    params, config = scenario_from_table(table, ["laws.lqr.r_att=3.5"])
    assert config.controller == "lqr"
    assert params.laws.lqr.q_z == 2.0 and params.laws.lqr.r_att == 3.5
    assert params.laws.lqr.q_zd == lqr.gains().q_zd  # the rest keep their defaults
    # the scenario as written by a command (a manifest, worst.toml) reads back the same
    again, _ = scenario_from_table(scenario_dict(params, config))
    assert again == params
    with pytest.raises(ConfigError, match=r"unknown key 'q_zz'.*did you mean 'q_z'"):
        scenario_from_table({**table, "laws": {"lqr": {"q_zz": 1.0}}})
    with pytest.raises(ConfigError, match=r"laws.lqr.r_z = 0: out of range"):
        scenario_from_table(table, ["laws.lqr.r_z=0"])
    with pytest.raises(ConfigError, match=r"no plugin law 'lqq' \(did you mean 'lqr'\?\)"):
        scenario_from_table(table, ["laws.lqq.q_z=1"])


def test_a_scenario_without_its_plugin_refuses_the_law_and_its_gains(lqr):
    with pytest.raises(ConfigError, match="does not load"):
        scenario_from_table({"controller": "lqr"})
    with pytest.raises(ConfigError, match="the scenario loads no plugin"):
        scenario_from_table({"laws": {"lqr": {"q_z": 1.0}}})


@pytest.mark.parametrize(
    "argv, part",
    [
        (["simulate", "--plugin", "{lqr}", "--set", "laws.lqr.q_zz=1"], "did you mean 'q_z'"),
        (
            ["simulate", "--set", 'plugins=["no_such_module_xyz"]'],
            "cannot import module 'no_such_module_xyz'",
        ),
        (["simulate", "--plugin", "{lqr}", "--controller", "lqx"], "did you mean 'lqr'"),
        (
            ["sweep", "{cfg}", "--out", "{out}", "--set", 'sweep.controllers=["pid"]'],
            "does not apply",
        ),
    ],
)
def test_cli_mistakes_are_one_error_line(argv, part, lqr_path, tmp_path, capsys, monkeypatch):
    from mfsmc_jax.engine import parallel

    monkeypatch.setattr(parallel, "use_cpu_devices", lambda n=None: None)  # JAX may be started
    cfg = tmp_path / "s.toml"
    cfg.write_text(f'[scenario]\nplugins = ["{lqr_path}"]\n[sweep]\n[sweep.grid]\n"laws.lqr.q_z" = [1.0]\n')
    fill = {"lqr": lqr_path, "cfg": str(cfg), "out": str(tmp_path / "o")}
    assert cli.main([a.format(**fill) for a in argv]) == 2
    assert part in one_line_error(capsys)


def test_every_command_validates_a_plugin_law_from_its_config(lqr_path, tmp_path):
    """tune's default gains are the law's own; margin searches one; falsify, estimate and
    sensitivity take --controller lqr when the config's [scenario] loads the plugin."""
    from mfsmc_jax.config import estimate, falsify, margin, sensitivity, tune

    scen = {"plugins": [lqr_path], "duration": 1.0}
    t = tune.tune_from_table({"scenario": scen, "sweep": {"seeds": 1}, "tune": {}}, "lqr", budget=100)
    assert t.gains == tuple(f"laws.lqr.{g}" for g in controllers.get("lqr").gains._fields)
    m = margin.prepare({"scenario": scen, "sweep": {"controllers": ["lqr"]}}, "laws.lqr.q_z", 0.1, 10.0)
    assert [p.law for p in m.plans] == ["lqr"]
    rnd = {"plant.mass_scale": {"uniform": [0.9, 1.1]}}
    falsify.falsify_from_table(
        {"scenario": scen, "sweep": {}, "falsify": {"box": {"plant.mass_scale": [0.9, 1.1]}}},
        "lqr",
        budget=100,
    )
    estimate.estimate_from_table({"scenario": scen, "sweep": {"random": rnd}, "estimate": {}}, "lqr")
    sensitivity.sensitivity_from_table({"scenario": scen, "sweep": {"random": rnd}}, "lqr")


def test_sweep_axis_of_a_law_applies_to_that_law_only(lqr_path):
    raw = {"scenario": {"plugins": [lqr_path]}, "sweep": {"controllers": ["lqr", "pid"]}}
    raw["sweep"]["grid"] = {"laws.lqr.q_z": [1.0, 2.0]}
    with pytest.raises(ConfigError, match="does not apply to controller 'pid'"):
        sweep_from_table(raw)


# --------------------------------------------------------------------------------------------
# The example's design against python-control


def _reference_channels(model, dt):
    """(A, B) of z, phi, theta, psi by python-control: the hover linearisation written out here,
    ``control.c2d`` (ZOH), then the integral of the error ``i += dt p``."""
    out = []
    for b, d in [
        (1 / model.mass, model.kt / model.mass),
        (1 / model.Ix, 0),
        (1 / model.Iy, 0),
        (1 / model.Iz, 0),
    ]:
        A = [[0, 1, 0], [0, -d, b], [0, 0, -1 / model.tau]]
        sysd = control.c2d(control.ss(A, [[0], [0], [1 / model.tau]], np.eye(3), 0), dt, "zoh")
        Ad = np.zeros((4, 4))
        Ad[:3, :3], Ad[3, 0], Ad[3, 3] = sysd.A, dt, 1.0
        Bd = np.vstack([sysd.B, [[0.0]]])
        out.append((Ad, Bd))
    return out


def _reference_gains(gains):
    z = (np.diag([gains.q_z, gains.q_zd, 0, gains.q_zi]), gains.r_z)
    att = (np.diag([gains.q_att, gains.q_attd, 0, gains.q_atti]), gains.r_att)
    return [z, att, att, att]


def _init_gains(lqr, params, config):
    est0 = Estimate(*(jnp.zeros((), jnp.float32),) * 12)
    return np.asarray(lqr.init(est0, params, config).K, dtype=np.float64)


def test_closed_loop_poles_match_python_control(lqr, lqr_path):
    """Pass rule, set before looking: every channel's closed-loop poles within 1e-5 of
    ``control.dlqr``'s, its gains within 1e-4 relative (the law stores them in float32), and all
    poles inside the unit circle."""
    params, config = scenario_from_table({"plugins": [lqr_path], "controller": "lqr"})
    K = _init_gains(lqr, params, config)
    for c, ((A, B), (Q, R)) in enumerate(
        zip(_reference_channels(params.model, config.dt), _reference_gains(params.laws.lqr))
    ):
        K_ref, _, E_ref = control.dlqr(A, B, Q, R)
        E = np.linalg.eigvals(A - B @ K[c : c + 1])
        assert np.allclose(np.sort_complex(E), np.sort_complex(E_ref), atol=1e-5), c
        assert np.allclose(K[c], K_ref[0], rtol=1e-4, atol=1e-12), c
        assert np.all(np.abs(E_ref) < 1)


def test_each_flight_of_a_batch_gets_its_own_design(lqr, lqr_path):
    """A batch whose rows differ in a weight and in the nominal mass: row i's gains are the
    python-control design of row i (the nominal model is the flight's, not a constant)."""
    params, config = scenario_from_table({"plugins": [lqr_path], "controller": "lqr"})
    batch = jax.tree.map(lambda x: np.full((3,), x, np.float32), params)
    batch = batch._replace(
        laws=batch.laws._replace(lqr=batch.laws.lqr._replace(q_z=np.array([0.3, 3.0, 0.3], np.float32))),
        model=batch.model._replace(mass=np.array([0.429, 0.429, 0.6], np.float32)),
    )
    est0 = Estimate(*(jnp.zeros((), jnp.float32),) * 12)
    K = np.asarray(jax.jit(jax.vmap(lambda p: lqr.init(est0, p, config).K))(batch), dtype=np.float64)
    for i in range(3):
        row = jax.tree.map(lambda x: float(x[i]), batch)
        (A, B), (Q, R) = _reference_channels(row.model, config.dt)[0], _reference_gains(row.laws.lqr)[0]
        assert np.allclose(K[i, 0], control.dlqr(A, B, Q, R)[0][0], rtol=1e-4), i
    assert not np.allclose(K[0, 0], K[1, 0]) and not np.allclose(K[0, 0], K[2, 0])


# --------------------------------------------------------------------------------------------
# Through the command line, from the copy outside the package


def test_a_cli_sweep_of_the_copy_records_the_plugin_and_resume_checks_it(
    lqr_path, tmp_path, capsys, monkeypatch
):
    """A sweep of the copy (``--plugin PATH``) over one of its gains: the manifest records module,
    version and source hash; resuming the finished folder (from its manifest alone) flies
    nothing; a changed source is refused in one error line. The one compile of this module; the
    linear analysis is left out (its compile takes minutes here; the tags are checked below, and
    ``margin --linear`` was run by hand: CHANGELOG)."""
    cfg = tmp_path / "lqr_sweep.toml"
    cfg.write_text(
        '[scenario]\ncontroller = "lqr"\nduration = 1.0\n'
        '[sweep]\nseeds = 1\n[sweep.grid]\n"laws.lqr.q_z" = [0.3, 3.0]\n'
    )
    from mfsmc_jax.engine import parallel

    monkeypatch.setattr(parallel, "use_cpu_devices", lambda n=None: None)  # JAX may be started
    out = tmp_path / "out"
    argv = ["sweep", str(cfg), "--plugin", lqr_path, "--out", str(out), "--quiet"]
    assert cli.main(argv) == 0, capsys.readouterr().err
    manifest = results.load_manifest(out)
    (rec,) = manifest["plugins"]
    source = Path(lqr_path).read_bytes()
    assert (
        rec["file"] == str(Path(lqr_path).resolve()) and rec["version"] == "0.1.0" and rec["laws"] == ["lqr"]
    )
    assert rec["sha256"] == hashlib.sha256(source).hexdigest()
    table = pd.read_parquet(out / "results.parquet")
    assert list(table["laws.lqr.q_z"]) == pytest.approx([0.3, 3.0])
    assert (table["status"] == "stable").all()
    assert cli.main(["sweep", "--resume", "--out", str(out), "--quiet"]) == 0
    assert results.load_manifest(out)["flights_this_run"] == 0
    manifest["plugins"][0]["sha256"] = "0" * 64  # as if the law's source had changed since
    results.write_json(out / "manifest.json", manifest)
    capsys.readouterr()
    assert cli.main(["sweep", "--resume", "--out", str(out), "--quiet"]) == 2
    assert "a plugin law changed since the sweep started" in one_line_error(capsys)


def test_the_linear_tags_cover_the_state_and_validation_takes_them(lqr, lqr_path):
    """The LQR's tags cover its carry (no compile); sweep.linear accepts the law for its tags."""
    from mfsmc_jax.analysis import linear
    from mfsmc_jax.analysis.linear import state
    from mfsmc_jax.flight import closed_loop

    params, config = scenario_from_table({"plugins": [lqr_path], "controller": "lqr", "max_delay": 0.01})
    lay = linear.layout(config)
    state.check_covered(closed_loop.initial_carry(params, config), lay)
    assert {f"ctrl.{d}.{f}" for d in ("z", "psi") for f in ("ua", "integral")} <= set(lay.labels)
    sw = sweep_from_table(
        {"scenario": {"plugins": [lqr_path]}, "sweep": {"controllers": ["lqr"], "linear": True}}
    )
    assert sw.linear
    with pytest.raises(ConfigError, match="cannot serve it"):
        sweep_from_table(
            {"scenario": {"plugins": [lqr_path]}, "sweep": {"controllers": ["lqr", "hosm"], "linear": True}}
        )


def test_a_worker_imports_the_plugin_a_task_names(lqr_path, tmp_path):
    """What a Dask worker does with a margin batch, in a fresh process: the gains unpickle
    without the plugin's types, then the task's specs load the law it will trace."""
    params, _ = scenario_from_table({"plugins": [lqr_path], "controller": "lqr", "laws": {"lqr": {"q_z": 2}}})
    blob = tmp_path / "params.pkl"
    blob.write_bytes(pickle.dumps(params))
    specs = [p["spec"] for p in plugins.provenance(params)]
    code = (
        "import pickle, sys; from mfsmc_jax import controllers; from mfsmc_jax.engine import cluster;"
        f"p = pickle.loads(open({str(blob)!r}, 'rb').read()); assert 'lqr' not in controllers.LAWS;"
        f"cluster._load_plugins({specs!r}); print(controllers.get('lqr').name, p.laws.lqr.q_z)"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["lqr", "2.0"]


# --------------------------------------------------------------------------------------------
# Folders without plugins


def test_a_folder_of_the_previous_release_keeps_its_digests(tmp_path):
    """The sweep rebuilt from a manifest written by main (45f11c2) has that manifest's config,
    resolved and rules digests; with the same build versions, --resume accepts the folder and
    flies nothing."""
    from mfsmc_jax.engine import sweep as engine
    from mfsmc_jax.runtime import build_versions

    manifest = results.load_manifest(OLD_SWEEP)
    sw = sweep_from_manifest(manifest)
    assert sw.params.laws == () and "laws" not in scenario_dict(sw.params, sw.config)
    assert sw.digest() == manifest["config_hash"]
    assert sw.resolved_digest() == manifest["build"]["resolved_digest"]
    assert engine.rules_digest(sw) == manifest["build"]["rules_digest"]
    folder = tmp_path / "old"
    shutil.copytree(OLD_SWEEP, folder)
    if dict(build_versions()) != manifest["build"]["versions"]:
        # another numpy or jax than the folder's: --resume rightly refuses another build, which
        # is not what this test is about, so the copy says it was made by this one
        copy = results.load_manifest(folder)
        copy["build"]["versions"] = dict(build_versions())
        results.write_json(folder / "manifest.json", copy)
    table = engine.run_sweep(sw, folder, resume=True, progress=False)
    assert len(table) == 2 and results.load_manifest(folder)["flights_this_run"] == 0
    assert "plugins" not in results.load_manifest(folder)


def test_default_scenario_layout_has_no_plugin_keys():
    params, config = default_params(), SimConfig()
    d = scenario_dict(params, config)
    assert "plugins" not in d and "laws" not in d


def test_a_module_on_the_python_path_loads_by_name(copy_dir, monkeypatch):
    monkeypatch.syspath_prepend(str(copy_dir))
    params, config = scenario_from_table({"plugins": ["lqr_copy"], "controller": "lqr"})
    assert plugins.plugin_of("lqr").module == "lqr_copy" and params.laws._fields == ("lqr",)
    assert scenario_dict(params, config)["plugins"] == ["lqr_copy"]


def test_an_entry_point_of_the_group_loads_by_its_name(copy_dir, monkeypatch):
    """An installed package's entry point (group mfsmc_jax.laws) names the module to load."""
    import importlib.metadata

    monkeypatch.syspath_prepend(str(copy_dir))
    ep = importlib.metadata.EntryPoint(name="my_laws", value="lqr_copy", group=plugins.ENTRY_POINT_GROUP)
    seen = []

    def entry_points(group):
        seen.append(group)
        return [ep]

    monkeypatch.setattr(importlib.metadata, "entry_points", entry_points)
    params, _ = scenario_from_table({"plugins": ["my_laws"], "controller": "lqr"})
    assert seen == [plugins.ENTRY_POINT_GROUP] and params.laws._fields == ("lqr",)
    assert plugins.plugin_of("lqr").spec == "my_laws" and plugins.plugin_of("lqr").module == "lqr_copy"


def test_estimate_and_sensitivity_folders_record_the_plugin_and_resume_checks_it(lqr_path, tmp_path):
    """estimate and sensitivity manifests carry the plugin's provenance (module, version, source
    hash) and their --resume refuses a folder whose recorded source differs (no flight: the
    checks run before any)."""
    from mfsmc_jax.config import estimate, sensitivity
    from mfsmc_jax.engine import estimate as estimate_engine
    from mfsmc_jax.engine import sensitivity as sensitivity_engine

    scen = {"plugins": [lqr_path], "duration": 1.0}
    rnd = {"plant.mass_scale": {"uniform": [0.9, 1.1]}}
    job = estimate.estimate_from_table({"scenario": scen, "sweep": {"random": rnd}, "estimate": {}}, "lqr")
    recorded = plugins.provenance(job.sweep.params)
    assert [p["sha256"] for p in recorded] == [hashlib.sha256(Path(lqr_path).read_bytes()).hexdigest()]

    est_dir = tmp_path / "est"
    est_dir.mkdir()
    stale = [{**recorded[0], "sha256": "0" * 64}]
    # a folder this job started, but with another source of the plugin recorded
    manifest = {
        "kind": "estimate",
        "command": "estimate",
        "job_digest": estimate_engine.job_digest(job),
        "build": estimate_engine.build_record(job.sweep),
        "plugins": stale,
    }
    results.write_json(est_dir / "manifest.json", manifest)
    with pytest.raises(ConfigError, match="a plugin law changed since the run started.*sha256"):
        estimate_engine.check_resume(job, est_dir, resume=True)
    results.write_json(est_dir / "manifest.json", {**manifest, "plugins": recorded})
    assert estimate_engine.check_resume(job, est_dir, resume=True) is not None

    sens = sensitivity.sensitivity_from_table({"scenario": scen, "sweep": {"random": rnd}}, "lqr")
    new = sensitivity_engine.manifest(sens, "cpu")
    assert new["plugins"] == recorded
    with pytest.raises(ConfigError, match="a plugin law changed since the run started"):
        sensitivity_engine.check_resume({**new, "plugins": stale}, new, tmp_path / "sens")
    sensitivity_engine.check_resume(new, new, tmp_path / "sens")
