"""`mfsmc-jax tune`: CMA-ES gain tuning (mfsmc_jax/config/tune.py, mfsmc_jax/engine/tune.py).

* the optimiser loop finds the known minimum of an analytic function (no flights);
* a roll PID tuned on a short roll step beats the pole-placement PID (controllers.pid_design) on the
  same flights, and on flights it was not tuned on;
* tuned.toml is a complete scenario that loads back with exactly the tuned gains;
* bad input: one ConfigError naming the key (one `error:` line and exit 2 from the CLI);
* Ctrl-C keeps the history of the finished generations.

One small tuning run (``tuned``, through the CLI) is shared by the flight tests: one compile.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pandas as pd
import pytest

from mfsmc_jax import cli, streams
from mfsmc_jax.analysis import search
from mfsmc_jax.config import ConfigError, load_scenario, scenario_dict
from mfsmc_jax.config import tune as tcfg
from mfsmc_jax.config.scenario import read_toml
from mfsmc_jax.controllers.pid_design import pole_placement_pid
from mfsmc_jax.engine import tune as eng
from mfsmc_jax.outputs import tune as outputs
from mfsmc_jax.params import DEFAULT_PID, get_path
from mfsmc_jax.runtime import Interrupted

EXAMPLE = "sweeps/tune_pid_roll.toml"
# A smaller run of the example: 2 flights per candidate, population 6, 12 generations.
SMALL = ["sweep.seeds=2", "tune.population=6"]
SMALL_BUDGET = 6 * 2 * 12
# The fixture's held-out flights: 6 seeds from seed 1, so 2 x 6 = 12 flights, the tuning batch's
# size (6 candidates x 2 flights): the same kernel, no compile of its own.
HOLDOUT = ["tune.holdout_seeds=6", "tune.holdout_seed=1"]


def small_tune(*extra: str, budget: int = SMALL_BUDGET):
    return tcfg.load_tune(EXAMPLE, "pid", budget, 0, [*SMALL, *extra])


@pytest.fixture(scope="module")
def tuned(tmp_path_factory):
    """The small example run through the CLI: ``(out folder, stdout)``."""
    mp = pytest.MonkeyPatch()
    from mfsmc_jax.engine import parallel

    mp.setattr(parallel, "use_cpu_devices", lambda n=None: None)  # the backend may be up already
    out = tmp_path_factory.mktemp("tune") / "run"
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        argv = ["tune", EXAMPLE, "--controller", "pid", "--out", str(out), "--budget", str(SMALL_BUDGET)]
        rc = cli.main([*argv, "--devices", "1", "--quiet", "--set", *SMALL, *HOLDOUT])
    mp.undo()
    assert rc == 0
    return out, buf.getvalue()


# --------------------------------------------------------------------------------------------
# The optimiser on an analytic function


def test_box_maps_log_and_linear_gains_to_the_unit_box():
    box = search.Box.of([1e-3, -1.0, 0.0], [1e-1, 1.0, 4.0])
    x = np.array([[1e-2, 0.0, 1.0], [1e-3, -1.0, 0.0], [1e-1, 1.0, 4.0]])
    u = box.to_unit(x)
    np.testing.assert_allclose(u, [[0.5, 0.5, 0.25], [0, 0, 0], [1, 1, 1]], atol=1e-12)
    np.testing.assert_allclose(box.from_unit(u), x, rtol=1e-12)
    assert list(box.log) == [True, False, False]


def test_minimise_finds_the_minimum_of_a_shifted_quadratic_in_log_gain_space():
    optimum = np.array([0.02, 3.0, 0.5])
    box = search.Box.of([1e-3, 0.1, 0.01], [1.0, 100.0, 10.0])

    def f(x: np.ndarray) -> np.ndarray:
        return np.sum((np.log10(x) - np.log10(optimum)) ** 2, axis=1)

    start = [0.2, 0.3, 0.05]  # a decade off in each gain
    seen = []
    res = search.minimise(
        f, start, box, sigma0=0.2, population=8, generations=60, seed=3, names=["a", "b", "c"],
        per_candidate=5, on_generation=seen.append,
    )  # fmt: skip
    assert res.start_cost == pytest.approx(3.0)  # the first candidate is the start itself
    np.testing.assert_allclose(np.log10(res.best), np.log10(optimum), atol=0.01)
    assert res.best_cost < 1e-4
    h = res.history
    assert list(h.columns[:7]) == list(search.HISTORY_COLUMNS) and list(h.columns[7:]) == ["a", "b", "c"]
    assert (np.diff(h["best_cost"]) <= 0).all() and (h["pop_min"] >= h["best_cost"] - 1e-15).all()
    assert h["flights"].iloc[0] == 8 * 5 and h["flights"].iloc[-1] == res.evaluations * 5
    assert len(seen) == len(h) and res.generations == len(h) and not res.interrupted


def test_minimise_is_reproducible_for_a_seed():
    box = search.Box.of([0.1, 0.1], [10.0, 10.0])

    def f(x):
        return np.sum(np.log(x) ** 2, axis=1)

    a = search.minimise(f, [2.0, 5.0], box, sigma0=0.3, population=6, generations=5, seed=7)
    b = search.minimise(f, [2.0, 5.0], box, sigma0=0.3, population=6, generations=5, seed=7)
    pd.testing.assert_frame_equal(a.history, b.history, check_exact=True)


# --------------------------------------------------------------------------------------------
# Cost


def test_flight_cost_weighs_the_terms_and_the_unstable_penalty_dominates():
    w = dict(tcfg.COST_DEFAULTS)
    rows = pd.DataFrame(
        {name: [0.01, 0.01, 0.01, np.nan] for name in tcfg.COST_METRICS}
        | {"status": ["stable", "marginal", "unstable", "stable"]}
    )
    c = eng.flight_costs(rows, w)
    terms = sum(w[k] * 0.01 for k in tcfg.COST_METRICS)
    np.testing.assert_allclose(c[:3], [terms, terms + w["marginal"], terms + w["unstable"]])
    assert c[3] == w["unstable"]  # NaN metrics: the flight counts as unstable
    # a diverged flight at the divergence limits still costs more than any stable one could
    worst_stable = 5.0 + 3 * 1.2 * 1.0
    assert w["unstable"] > 10 * worst_stable


# --------------------------------------------------------------------------------------------
# Config: defaults and bad input (no flights)


def test_defaults_gains_population_bounds():
    t = tcfg.tune_from_table({}, "pid")
    assert len(t.gains) == 12 and all(p.split(".")[-1] in ("kp", "ki", "kd") for p in t.gains)
    assert t.population == 4 + math.floor(3 * math.log(12)) == 11
    x0 = DEFAULT_PID.phi.kp
    i = t.gains.index("pid.phi.kp")
    assert (t.lo[i], t.hi[i], t.start[i]) == pytest.approx((x0 / 10, 10 * x0, x0))
    assert t.generations == tcfg.DEFAULT_GENERATIONS and t.flights_per_candidate == 1
    m = tcfg.tune_from_table({}, "mfsmc_state")
    assert m.gains == ("mfsmc.lam", "mfsmc.sigma", "mfsmc.eta") and m.population == 7
    h = tcfg.tune_from_table({}, "hosm")
    assert h.hi[h.gains.index("hosm.alpha_z")] == 1.0  # clipped to the allowed (0, 1]
    # the config's sweep.controllers are replaced by --controller
    t = tcfg.tune_from_table({"sweep": {"controllers": ["pid", "hosm"], "seeds": 3}}, "hosm")
    assert t.sweep.controllers == ("hosm",) and t.flights_per_candidate == 3


def _roll(**tune):
    return {"scenario": {"duration": 1.0}, "sweep": {"seeds": 2}, "tune": tune}


GAINS = ["pid.phi.kp", "pid.phi.kd"]
BAD = [
    (_roll(gains=["pid.phi.kq"]), "pid", None, "tune.gains = \"pid.phi.kq\": unknown parameter path"),
    (_roll(gains=["pid.phi"]), "pid", None, "a group, not one parameter"),
    (_roll(gains=["mfsmc.lam"]), "pid", None, "controller 'pid' does not read [mfsmc]"),
    (_roll(gains=["model.tau"]), "pid", None, "controller 'pid' does not read [model]"),
    (_roll(gains=["duration"]), "pid", None, "static setting"),
    (_roll(gains=[]), "pid", None, "tune.gains = []"),
    (_roll(gains=GAINS, bounds={"pid.phi.kp": [0.01, 0.01]}), "pid", None, "'pid.phi.kp' = [0.01, 0.01]: empty or inverted"),
    (_roll(gains=GAINS, bounds={"pid.phi.kp": [0.1, 0.001]}), "pid", None, "'pid.phi.kp' = [0.1, 0.001]: empty or inverted"),
    (_roll(gains=GAINS, bounds={"pid.phi.kp": [-1.0, 1.0]}), "pid", None, "'pid.phi.kp' = [-1.0, 1.0]: out of range"),
    (_roll(gains=GAINS, bounds={"pid.phi.kp": [0.1, 1.0]}), "pid", None, "does not contain the starting value"),
    (_roll(gains=GAINS, bounds={"pid.phi.kp": [0.1]}), "pid", None, "tune.bounds.'pid.phi.kp' = [0.1]"),
    (_roll(gains=GAINS, bounds={"pid.z.kp": [0.1, 1.0]}), "pid", None, "not a tuned gain"),
    (_roll(gains=GAINS), "pid", 6 * 2 - 1, "--budget = 11: less than one generation (6 candidates x 2 flights)"),
    (_roll(population=1), "pid", None, "tune.population = 1"),
    (_roll(sigma0=0), "pid", None, "tune.sigma0 = 0"),
    (_roll(cost={"rms_x": 1.0}), "pid", None, "tune.cost.rms_x = 1.0: unknown key 'rms_x'"),
    (_roll(cost={"unstable": -1}), "pid", None, "tune.cost.unstable = -1"),
    (_roll(colour="red"), "pid", None, "tune.colour"),
    (_roll(), "nosuchlaw", None, "--controller = \"nosuchlaw\""),
    (_roll(holdout_seeds=-1), "pid", None, "tune.holdout_seeds = -1"),
    (_roll(holdout_seeds="8"), "pid", None, "tune.holdout_seeds = \"8\""),
    (_roll(holdout_seeds=4, holdout_seed=2**32), "pid", None, "tune.holdout_seed = 4294967296: allowed: an integer in [0, 4294967295]"),
    (_roll(holdout_seeds=4, holdout_seed=-1), "pid", None, "tune.holdout_seed = -1: allowed: an integer in [0, 4294967295]"),
]  # fmt: skip


@pytest.mark.parametrize("raw, law, budget, message", BAD, ids=[b[3][:40] for b in BAD])
def test_bad_input_is_one_config_error_naming_the_key(raw, law, budget, message):
    with pytest.raises(ConfigError) as e:
        tcfg.tune_from_table(raw, law, budget)
    assert message in str(e.value)


def test_holdout_flights_are_the_sweep_on_the_held_out_streams():
    t = tcfg.tune_from_table(_roll(holdout_seeds=5), "pid")
    assert t.holdout is not None and (t.holdout.seeds, t.holdout.seed) == (5, t.sweep.seed)
    assert (t.sweep.stream, t.holdout.stream) == ("sweep", "holdout")
    assert (t.holdout.noise_tag, t.holdout.axes_tag) == (streams.HOLDOUT_NOISE, streams.HOLDOUT_AXES)
    assert t.holdout.controllers == ("pid",) and t.holdout.params == t.sweep.params
    assert tcfg.tune_from_table(_roll(), "pid").holdout is None


def test_flights_to_a_fraction_of_the_improvement():
    h = pd.DataFrame({"flights": [10, 20, 30, 40], "best_cost": [1.0, 0.6, 0.52, 0.5]})
    assert eng.flights_to_fraction(h, 1.0, 0.5, 0.5) == 20  # 0.6 <= 1 - 0.5 * 0.5 = 0.75
    assert eng.flights_to_fraction(h, 1.0, 0.5, 0.9) == 30  # 0.52 <= 0.55
    assert eng.flights_to_fraction(h, 1.0, 0.5, 1.0) == 40
    assert eng.flights_to_fraction(h, 0.5, 0.5, 0.9) == 0  # no improvement to make


def test_a_swept_gain_and_a_zero_start_without_bounds_are_errors():
    raw = {"sweep": {"grid": {"pid.phi.kp": [0.001, 0.002]}}, "tune": {"gains": ["pid.phi.kp"]}}
    with pytest.raises(ConfigError, match="also an axis of"):
        tcfg.tune_from_table(raw, "pid")
    raw = {"scenario": {"pid": {"phi": {"ki": 0.0}}}, "tune": {"gains": ["pid.phi.ki"]}}
    with pytest.raises(ConfigError, match=r"tune.bounds.'pid.phi.ki': missing, and the starting value is 0"):
        tcfg.tune_from_table(raw, "pid")
    with pytest.raises(ConfigError, match="unknown tune key"):
        tcfg.tune_from_table({}, "pid", overrides=["tune.nope=1"])
    with pytest.raises(ConfigError, match="one law"):
        tcfg.tune_from_table({}, "pid", overrides=['sweep.controllers=["hosm"]'])


@pytest.mark.parametrize(
    "extra, key",
    [
        (["--set", 'tune.gains=["mfsmc.lam"]'], "tune.gains"),
        (["--set", "tune.bounds.pid.phi.kp=[0.2, 0.1]"], "tune.bounds.'pid.phi.kp'"),
        (["--budget", "5"], "--budget"),
    ],
)
def test_cli_bad_input_is_one_error_line_and_exit_2(tmp_path, capsys, extra, key):
    rc = cli.main(["tune", EXAMPLE, "--controller", "pid", "--out", str(tmp_path / "o"), *extra])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("error: ") and key in err[0]
    assert not (tmp_path / "o").exists()


# --------------------------------------------------------------------------------------------
# Ctrl-C


class Interrupting:
    """An evaluator that raises KeyboardInterrupt in generation ``at`` (optionally after it ran)."""

    def __init__(self, at: int, after: bool):
        self.at, self.after, self.calls = at, after, 0

    def __call__(self, x: np.ndarray) -> np.ndarray:
        self.calls += 1
        costs = np.sum(np.log(x) ** 2, axis=1)
        if self.calls == self.at:
            raise Interrupted(finished=True, value=costs) if self.after else KeyboardInterrupt()
        return costs


@pytest.mark.parametrize("after, kept", [(False, 2), (True, 3)])
def test_ctrl_c_keeps_the_history_of_the_finished_generations(tmp_path, after, kept):
    t = small_tune()
    r = eng.run(t, tmp_path, evaluate=Interrupting(3, after))
    assert r.result.interrupted and r.result.stop == "interrupted" and r.result.generations == kept
    on_disk = pd.read_parquet(tmp_path / "history.parquet")
    assert list(on_disk["generation"]) == list(range(1, kept + 1))
    assert on_disk["flights"].iloc[-1] == kept * t.flights_per_generation


def test_ctrl_c_during_the_held_out_flights_keeps_the_search(tmp_path, monkeypatch):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(eng, "holdout_rows", interrupted)
    t = small_tune(*HOLDOUT)
    r = eng.run(t, tmp_path, evaluate=Interrupting(0, False))  # never interrupts the search
    assert r.holdout is None and r.result.interrupted and r.result.generations == t.generations
    written = outputs.write_outputs(r, tmp_path, {"mfsmc_jax": "test", "jax": "test"})
    assert not (tmp_path / "holdout.parquet").exists() and tmp_path / "tuned.toml" in written
    m = json.loads((tmp_path / "manifest.json").read_text())
    assert m["finished"] is False and m["holdout"] == {"seeds": 6, "seed": 1}


def test_cli_ctrl_c_writes_what_it_kept_and_says_how_to_restart(tmp_path, monkeypatch, capsys):
    from mfsmc_jax.engine import parallel

    monkeypatch.setattr(parallel, "use_cpu_devices", lambda n=None: None)
    monkeypatch.setattr(eng, "FlightEvaluator", lambda *a, **k: Interrupting(3, False))
    out = tmp_path / "run"
    rc = cli.main(["tune", EXAMPLE, "--controller", "pid", "--out", str(out), "--devices", "1", "--quiet"])
    err = capsys.readouterr().err
    assert rc == 130 and "2 finished generation(s) are kept" in err and "no --resume" in err
    assert len(pd.read_parquet(out / "history.parquet")) == 2
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["finished"] is False and manifest["stop"] == "interrupted"
    assert manifest["kind"] == "tune"  # the folder's kind (mfsmc_jax.engine.folders)


# --------------------------------------------------------------------------------------------
# Flights: a tuned PID against the pole-placement PID


@pytest.mark.slow
def test_tune_writes_history_manifest_figure_and_a_summary(tuned):
    out, stdout = tuned
    for name in (
        "tuned.toml",
        "tune.toml",
        "history.parquet",
        "holdout.parquet",
        "manifest.json",
        "convergence.png",
    ):
        assert (out / name).is_file()
    assert (out / "tune.toml").read_text() == open(EXAMPLE).read()
    h = pd.read_parquet(out / "history.parquet")
    m = json.loads((out / "manifest.json").read_text())
    assert len(h) == 12 and h["flights"].iloc[-1] == SMALL_BUDGET == m["flights_used"]
    assert m["best_cost"] == h["best_cost"].iloc[-1] < m["start_cost"] and m["finished"]
    assert m["budget"] == SMALL_BUDGET and m["seed"] == 0 and "jax" in m["versions"]
    assert "tuning effort: 144 flights" in stdout and "pid.phi.kd" in stdout
    assert m["effort"]["90"] == eng.flights_to_fraction(h, m["start_cost"], m["best_cost"], 0.9) > 0
    held = pd.read_parquet(out / "holdout.parquet")
    assert list(held["gains"]) == ["start"] * 6 + ["tuned"] * 6 and set(held["controller"]) == {"pid"}
    for which in ("start", "tuned"):
        part = held[held["gains"] == which]
        assert m["holdout"][f"{which}_cost"] == pytest.approx(part["cost"].mean(), rel=1e-12)
        assert m["holdout"][f"{which}_rms_phi"] == pytest.approx(part["rms_phi"].mean(), rel=1e-12)
    assert "held-out flights (6 per gain set" in stdout


@pytest.mark.slow
def test_tuned_pid_beats_the_pole_placement_pid_on_the_same_flights(tuned):
    out, _ = tuned
    m = json.loads((out / "manifest.json").read_text())
    gains = list(m["gains"])
    start = np.array([m["gains"][p]["start"] for p in gains])
    best = np.array([m["gains"][p]["tuned"] for p in gains])
    design = pole_placement_pid().phi
    np.testing.assert_allclose(start, [design.kp, design.ki, design.kd])  # the example's start
    for seed in (0, 1):  # the flights it was tuned on, then 2 flights it never saw
        t = small_tune()
        if seed == 1:  # the held-out streams' flights of master seed 1
            t = dataclasses.replace(t, sweep=dataclasses.replace(t.sweep, seed=1, stream="holdout"))
        ev = eng.FlightEvaluator(t, 1)
        pad = [start] * (t.population - 2)  # the run's batch size: the kernel is compiled already
        costs = eng.candidate_costs(ev.flights(np.array([start, best, *pad])))[:2]
        if seed == 0:  # reproduces the run's costs (same flights, same batch)
            np.testing.assert_allclose(costs, [m["start_cost"], m["best_cost"]], rtol=1e-6)
        else:  # the run's held-out flights 0 and 1 are these (tune.holdout_seed = 1)
            assert (m["holdout"]["seeds"], m["holdout"]["seed"], m["holdout"]["flights"]) == (6, 1, 6)
            held = pd.read_parquet(out / "holdout.parquet")
            first = held[held["flight"] < 2].groupby("gains", sort=True)["cost"].mean()
            np.testing.assert_allclose(costs, [first["start"], first["tuned"]], rtol=1e-6)
        print(
            f"seed {seed}: pole placement {costs[0]:.5f}, tuned {costs[1]:.5f} ({1 - costs[1] / costs[0]:.0%} lower)"
        )
        assert costs[1] < 0.9 * costs[0]


@pytest.mark.slow
def test_tuned_toml_loads_back_with_exactly_the_tuned_gains(tuned):
    out, _ = tuned
    m = json.loads((out / "manifest.json").read_text())
    params, config = load_scenario(out / "tuned.toml")
    assert config.controller == "pid"
    for path, g in m["gains"].items():
        assert get_path(params, path) == g["tuned"]  # exactly
    t = small_tune()
    expected = scenario_dict(*eng.tuned_scenario(t, [g["tuned"] for g in m["gains"].values()]))
    assert scenario_dict(params, config) == expected  # everything else is the base scenario
    assert read_toml(out / "tuned.toml")["trajectory"]["z"]["steps"] == []
