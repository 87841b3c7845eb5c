"""`mfsmc-jax falsify`: worst-case search (mfsmc_jax/config/falsify.py, mfsmc_jax/engine/falsify.py).

* falsify finds an unstable flight in a box that holds some, and reports none in a box that holds
  none, both as established by a dense grid over the same box (one batch of flights);
* the worst.toml round trip: re-flying it on its recorded noise key gives the recorded cost;
* bad input: one ConfigError naming the key (one `error:` line and exit 2 from the CLI);
* Ctrl-C keeps the history of the finished generations;
* the shipped example config validates.

The flights are the example's (an 8 s PID hover from a 0.05 rad roll offset, sweeps/falsify_pid_delay.toml);
every falsify run uses population 6, so the kernel compiles once for them and once for the grid.
"""

from __future__ import annotations

import contextlib
import io
import json
import tomllib

import numpy as np
import pandas as pd
import pytest

from mfsmc_jax import cli
from mfsmc_jax.config import ConfigError, load_scenario
from mfsmc_jax.config import falsify as fcfg
from mfsmc_jax.engine import falsify as eng
from mfsmc_jax.flight.metrics import FlightMetrics
from mfsmc_jax.outputs import falsify as outputs
from mfsmc_jax.params import get_path
from mfsmc_jax.runtime import Interrupted

EXAMPLE = "sweeps/falsify_pid_delay.toml"
UNSTABLE_BOX = ["falsify.box.delay.input=[0.5, 0.8]", "falsify.box.plant.inertia_scale=[0.5, 0.7]"]
STABLE_BOX = ["falsify.box.delay.input=[0.0, 0.05]", "falsify.box.plant.inertia_scale=[0.5, 2.0]"]


def load(*overrides: str, budget: int | None = None, controller: str = "pid") -> fcfg.Falsify:
    return fcfg.load_falsify(EXAMPLE, controller, budget, 0, list(overrides))


@pytest.fixture
def no_cpu_split(monkeypatch):
    from mfsmc_jax.engine import parallel

    monkeypatch.setattr(parallel, "use_cpu_devices", lambda n=None: None)  # the backend may be up


def grid(f: fcfg.Falsify, n: int = 4, m: int = 3) -> np.ndarray:
    a = np.linspace(f.lo[0], f.hi[0], n)
    b = np.geomspace(f.lo[1], f.hi[1], m)
    return np.array([(x, y) for x in a for y in b])


@pytest.fixture(scope="module")
def dense():
    """Both boxes' dense grids flown as one batch: ``{"unstable": rows, "stable": rows}``."""
    fu, fs = load(*UNSTABLE_BOX), load(*STABLE_BOX)
    ev = eng.FalsifyEvaluator(fu)
    X = np.vstack([grid(fu), grid(fs)])
    ev(X)
    rows = ev.table()
    n = len(grid(fu))
    return {"unstable": rows[rows["candidate"] < n], "stable": rows[rows["candidate"] >= n]}


@pytest.fixture(scope="module")
def found(tmp_path_factory):
    """The falsifier on the box with instabilities, through the CLI: ``(out folder, stdout)``."""
    mp = pytest.MonkeyPatch()
    from mfsmc_jax.engine import parallel

    mp.setattr(parallel, "use_cpu_devices", lambda n=None: None)
    out = tmp_path_factory.mktemp("falsify") / "run"
    buf = io.StringIO()
    argv = ["falsify", EXAMPLE, "--controller", "pid", "--out", str(out), "--budget", "48"]
    with contextlib.redirect_stdout(buf):
        rc = cli.main([*argv, "--devices", "1", "--quiet", "--set", *UNSTABLE_BOX])
    mp.undo()
    assert rc == 0
    return out, buf.getvalue()


# --------------------------------------------------------------------------------------------
# Flights


@pytest.mark.slow
def test_falsify_finds_the_instability_the_dense_grid_shows(dense, found):
    assert (dense["unstable"]["status"] == "unstable").any()  # the box holds unstable flights
    out, stdout = found
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["stop"] == eng.STOP_UNSTABLE and manifest["worst"]["status"] == "unstable"
    assert manifest["kind"] == "falsify"  # the folder's kind (mfsmc_jax.engine.folders)
    first = manifest["first_unstable"]
    assert first is not None and 1 <= first["flights"] <= manifest["flights_used"] <= 48
    history = pd.read_parquet(out / "history.parquet")
    assert (
        bool(history["unstable_found"].iloc[-1])
        and history["flights_to_unstable"].iloc[-1] == first["flights"]
    )
    assert (history["worst_cost"].diff().dropna() >= 0).all()  # the worst so far never improves
    flights = pd.read_parquet(out / "flights.parquet")
    assert len(flights) == manifest["flights_used"]
    assert flights.loc[flights["order"] == first["flights"], "status"].item() == "unstable"
    assert (out / "worst_flight.png").stat().st_size > 10_000
    assert "first unstable flight: after" in stdout


@pytest.mark.slow
def test_falsify_reports_none_where_the_dense_grid_finds_none(dense):
    assert (dense["stable"]["status"] == "stable").all()  # the box holds no unstable flight
    f = load(*STABLE_BOX, budget=18)
    r = eng.run(f)
    assert r.first_unstable is None and r.result.stop == "budget" and r.flights_used == 18
    assert (r.evaluator.table()["status"] != "unstable").all()
    assert r.worst["cost"] < 1.0  # no penalty: the worst is a stable flight's RMS cost
    assert r.worst["cost"] <= dense["stable"]["cost"].max() * 1.5


@pytest.mark.slow
def test_worst_toml_reflies_the_worst_flight_to_round_off(found):
    out, _ = found
    manifest = json.loads((out / "manifest.json").read_text())
    worst = manifest["worst"]
    params, config = load_scenario(out / "worst.toml")  # a complete scenario file
    assert config.controller == "pid"
    for path, value in worst["params"].items():
        assert float(get_path(params, path)) == value  # float32 values, exact in TOML
    again = eng.refly(out)
    assert again["status"] == worst["status"]
    assert again["cost"] == pytest.approx(worst["cost"], rel=1e-6)
    assert worst["refly"]["abs_diff"] <= 1e-6 * abs(worst["cost"])
    text = (out / "worst.toml").read_text()
    assert any(
        f"Re-fly it: mfsmc-jax simulate {out / 'worst.toml'}" in line for line in text.splitlines()[:5]
    )
    assert tomllib.loads(text)["noise"] == {"seed": 0, "flight": worst["flight_id"]}


@pytest.mark.slow
def test_simulate_worst_toml_flies_exactly_the_worst_flight(found, tmp_path, capsys):
    """`mfsmc-jax simulate DIR/worst.toml`, no options: the [noise] table gives the worst flight's
    noise key, so it flies the flight write_outputs re-flew (the same one-flight kernel: bit for
    bit), the worst flight."""
    out, _ = found
    assert cli.main(["simulate", str(out / "worst.toml"), "--out", str(tmp_path)]) == 0
    assert "(the scenario's [noise])" in capsys.readouterr().out
    flown = json.loads((tmp_path / "metrics.json").read_text())
    worst = json.loads((out / "manifest.json").read_text())["worst"]
    assert flown["run"]["seed"] == 0 and flown["run"]["flight"] == worst["flight_id"]
    again = eng.refly(out, trace_every=4)  # simulate's default trace
    for name, value in again["metrics"].items():
        assert flown["metrics"][name] == (
            None if isinstance(value, float) and not np.isfinite(value) else value
        ), name
    assert again["status"] == worst["status"]  # so it is the worst flight, unstable here


# --------------------------------------------------------------------------------------------
# Cost, Ctrl-C (no flights)


def fake_rows(X: np.ndarray, per: int = 1, above: float = 0.7) -> pd.DataFrame:
    """Rows of a batch without flying: metrics 0.01, roll errors = delay, unstable where delay > above."""
    n = len(X) * per
    rows = pd.DataFrame(
        {"candidate": np.repeat(np.arange(len(X)), per), "flight": np.tile(np.arange(per), len(X))}
    )
    for name in FlightMetrics._fields:
        rows[name] = 0.01
    rows["max_phi"] = rows["rms_phi"] = np.repeat(X[:, 0], per)  # worse with the delay
    rows["diverged"] = False
    bad = np.repeat(X[:, 0] > above, per)
    rows["status"] = np.where(bad, "unstable", "stable")
    rows["cause"] = np.where(bad, "growing phi", "")
    assert len(rows) == n
    return rows


def test_objectives_weigh_their_terms_and_the_penalty_dominates():
    rows = fake_rows(np.array([[0.2, 1.0], [0.75, 1.0]]))
    rows.loc[0, "growth_z"], rows.loc[1, "growth_phi"] = np.nan, 0.3
    peak = eng.objective_costs(rows, "peak", fcfg.OBJECTIVES["peak"])
    np.testing.assert_allclose(peak, [0.2 + 0.03, 100 + 0.75 + 0.03])
    growth = eng.objective_costs(rows, "growth", fcfg.OBJECTIVES["growth"])
    np.testing.assert_allclose(growth, [0.01, 100.3])  # NaN left out; the largest rate
    rms = eng.objective_costs(rows, "rms", fcfg.OBJECTIVES["rms"])
    assert rms[1] - rms[0] == pytest.approx(100.0 + 0.55)


class Interrupting:
    """A ``fly`` that raises KeyboardInterrupt in generation ``at`` (optionally after it ran)."""

    def __init__(self, at: int, after: bool):
        self.at, self.after, self.calls = at, after, 0

    def __call__(self, X: np.ndarray) -> pd.DataFrame:
        self.calls += 1
        rows = fake_rows(np.minimum(X, 0.6))  # never unstable: the search would run on
        if self.calls == self.at:
            raise Interrupted(finished=True, value=rows) if self.after else KeyboardInterrupt()
        return rows


@pytest.mark.parametrize("after, kept", [(False, 2), (True, 3)])
def test_ctrl_c_keeps_the_history_of_the_finished_generations(tmp_path, after, kept):
    f = load(budget=60)
    r = eng.run(f, tmp_path, fly=Interrupting(3, after))
    assert r.result.interrupted and r.result.stop == "interrupted" and r.result.generations == kept
    on_disk = pd.read_parquet(tmp_path / "history.parquet")
    assert list(on_disk["generation"]) == list(range(1, kept + 1))
    assert on_disk["flights"].iloc[-1] == kept * f.flights_per_generation


def test_stop_at_unstable_and_the_random_baseline_count_the_same_flights(tmp_path):
    f = load(budget=60)
    edge = 0.875 * f.hi[0]  # the last eighth of the example's delay range is "unstable"
    for method in eng.METHODS:
        r = eng.run(f, fly=lambda X, per=1: fake_rows(X, per, above=edge), method=method)
        u = r.first_unstable
        assert u is not None and r.result.stop == eng.STOP_UNSTABLE and u["params"]["delay.input"] > edge
        assert r.flights_used == r.result.generations * f.flights_per_generation
        assert u["flights"] > r.flights_used - f.flights_per_generation  # found in the last generation


def test_the_random_baseline_is_uniform_in_the_normalised_box():
    """Rule fixed beforehand: over 200 generations of 6 points, each normalised coordinate's
    Kolmogorov-Smirnov distance to U(0, 1) is below the 0.1% critical value 1.949 / sqrt(n); the
    points lie in the box; a generation is reproducible and differs from the next and under
    another seed."""
    from scipy import stats

    from mfsmc_jax.analysis.search import Box

    f = load()
    box = Box.of(f.lo, f.hi)
    assert list(box.log) == [False, True]  # delay: linear (lo = 0); inertia: log (lo > 0)
    X = np.vstack([eng.random_points(f, g) for g in range(1, 201)])
    assert X.shape == (1200, 2) and np.all((X >= f.lo) & (X <= f.hi))
    U = box.to_unit(X)
    for j in range(2):
        assert stats.kstest(U[:, j], "uniform").statistic < 1.949 / np.sqrt(len(U))
    # in natural units the inertia scale is NOT uniform: its median is the geometric mean
    assert abs(np.median(X[:, 1]) - 1.0) < 0.1 and abs(np.median(X[:, 1]) - 1.25) > 0.1
    np.testing.assert_array_equal(eng.random_points(f, 3), X[12:18])
    other = fcfg.load_falsify(EXAMPLE, "pid", None, 1, [])
    assert not np.any(eng.random_points(other, 1) == X[:6])


def test_cli_ctrl_c_says_what_it_kept(tmp_path, monkeypatch, capsys, no_cpu_split):
    real = eng.FalsifyEvaluator

    def patched(f, n, log, threaded, fly=None, engine=None):
        return real(f, n, log, threaded, Interrupting(3, False), engine)

    monkeypatch.setattr(eng, "FalsifyEvaluator", patched)
    monkeypatch.setattr(outputs, "write_outputs", lambda run, out, v: [])  # no re-flight of a fake
    out = tmp_path / "run"
    rc = cli.main(["falsify", EXAMPLE, "--controller", "pid", "--out", str(out), "--budget", "60", "--quiet"])
    err = capsys.readouterr().err
    assert rc == 130 and "2 finished generation(s) are kept" in err and "no --resume" in err
    assert len(pd.read_parquet(out / "history.parquet")) == 2


# --------------------------------------------------------------------------------------------
# Config


def test_the_example_config_validates():
    f = load()
    assert f.paths == ("delay.input", "plant.inertia_scale") and f.stop_at_unstable
    assert f.lo == (0.0, 0.5) and f.hi == (0.16, 2.0) and f.population == 6 and f.objective == "rms"
    assert f.generations == 30 and f.flights_per_candidate == 1
    t = f.as_tune()
    assert t.gains == f.paths and t.start == pytest.approx((0.08, 1.0))  # the box's centre


@pytest.mark.parametrize(
    "extra, budget, controller, key",
    [
        (["falsify.box.delay.inptu=[0, 0.1]"], None, "pid", "falsify.box.'delay.inptu'"),
        (["falsify.box.delay.input=[0.3, 0.1]"], None, "pid", "empty or inverted"),
        (["falsify.box.delay.input=[0.1, 0.1]"], None, "pid", "empty or inverted"),
        (["falsify.box.plant.inertia_scale=[-1, 2]"], None, "pid", "out of range"),
        (["falsify.box.delay.input=[0, 0.9]"], None, "pid", "max_delay"),
        (["falsify.box.mfsmc.lam=[0.5, 2]"], None, "pid", "falsify.box.'mfsmc.lam'"),
        (["falsify.box.metrics.eval_start=[0, 1]"], None, "pid", "measurement setting"),
        (["falsify.box.duration=[1, 2]"], None, "pid", "static setting"),
        ([], 5, "pid", "--budget"),
        ([], None, "lqr", "--controller"),
        (["falsify.objective=worst"], None, "pid", "falsify.objective"),
        (["falsify.cost.rms_x=1"], None, "pid", "falsify.cost.rms_x"),
        (["falsify.objective=peak", "falsify.cost.rms_phi=1"], None, "pid", "falsify.cost.rms_phi"),
        (["falsify.stop_at_unstable=1"], None, "pid", "falsify.stop_at_unstable"),
        (["falsify.sigma0=2"], None, "pid", "falsify.sigma0"),
        (["falsify.pop=3"], None, "pid", "falsify key 'pop'"),
    ],
)
def test_bad_input_is_one_config_error_naming_the_key(extra, budget, controller, key):
    with pytest.raises(ConfigError) as e:
        load(*extra, budget=budget, controller=controller)
    assert key in str(e.value) and "\n" not in str(e.value)


def test_a_swept_box_path_is_an_error():
    raw = fcfg.cfgmod.read_toml(EXAMPLE)
    raw["sweep"]["grid"] = {"delay.input": [0.0, 0.1]}
    with pytest.raises(ConfigError, match="also an axis"):
        fcfg.falsify_from_table(raw, "pid")
    del raw["falsify"]
    with pytest.raises(ConfigError, match="falsify"):
        fcfg.falsify_from_table(raw, "pid")


@pytest.mark.parametrize(
    "extra, key",
    [
        (["--set", "falsify.box.delay.input=[0.3, 0.1]"], "falsify.box"),
        (["--budget", "3"], "--budget"),
        (["--set", "falsify.box.mfsmc.lam=[0.5, 2]"], "mfsmc.lam"),
    ],
)
def test_cli_bad_input_is_one_error_line_and_exit_2(tmp_path, capsys, extra, key):
    rc = cli.main(["falsify", EXAMPLE, "--controller", "pid", "--out", str(tmp_path / "o"), *extra])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("error: ") and key in err[0]
    assert not (tmp_path / "o").exists()
