"""The random streams (mfsmc_jax.streams): separate roots per role, the random-axis draws, seed bounds.

Rules fixed before the data were looked at:

* keys: over master seeds 0..7, 2**31 and 2**32 - 1, flight ids 0..127 and two axis paths, the
  raw key data of every role's key (noise, held-out noise, each random axis and its held-out twin,
  every role's root) are all distinct;
* draws (20 000 flights of one sweep, fixed seed): Kolmogorov-Smirnov distance below the 0.1%
  critical value ``1.949 / sqrt(n)`` against the configured distribution; sample mean within 4
  standard errors, sample standard deviation within 4 of its standard errors
  (``sigma / sqrt(2 n)``); the clipped fraction at ``max`` within 4 binomial standard errors of the
  normal tail probability; the correlation of two axes' draws below ``4 / sqrt(n)``.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import numpy as np
import pytest
from scipy import stats

from mfsmc_jax import cli, streams
from mfsmc_jax.config import ConfigError
from mfsmc_jax.config.sweep import Axis, sweep_from_table
from mfsmc_jax.engine import parallel
from mfsmc_jax.engine import sweep as es
from mfsmc_jax.engine.flights import run_flight
from mfsmc_jax.flight.noise import threefry2x32

N = 20_000
KS_CRIT = 1.949 / math.sqrt(N)  # 0.1% two-sided Kolmogorov critical value, large n
RANDOM = {
    "plant.mass_scale": {"uniform": [0.9, 1.1]},
    "actuator.tau": {"normal": [0.25, 0.02], "min": 0.05},  # 10 sigma: never reached (|z| <= 8.1)
    "plant.Ix": {"lognormal": [-4.4, 0.3], "min": 1e-6, "max": 1.0},  # bounds never reached
    "delay.input": {"normal": [0.004, 0.002], "min": 0.0, "max": 0.007},
}


def sweep(random=None, seed=5, stream="sweep"):
    raw = {
        "scenario": {"duration": 1.0},
        "sweep": {"controllers": ["pid"], "seeds": N, "seed": seed, "random": random or RANDOM},
    }
    sw = sweep_from_table(raw)
    return sw if stream == "sweep" else dataclasses.replace(sw, stream=stream)


@pytest.fixture(scope="module")
def draws():
    return es.random_values(sweep(), np.arange(N))


def data(key) -> tuple[int, int]:
    d = np.asarray(jax.random.key_data(key))
    return int(d[0]), int(d[1])


# --------------------------------------------------------------------------------------------
# Keys


def test_no_two_roles_ever_share_a_key():
    seeds = [*range(8), 2**31, 2**32 - 1]
    ids = np.arange(128, dtype=np.uint32)
    paths = ("plant.mass_scale", "delay.input")
    fold = jax.jit(
        jax.vmap(lambda k, i: jax.random.fold_in(jax.random.wrap_key_data(k), i), in_axes=(None, 0))
    )
    keys: dict[tuple[int, int], tuple] = {}

    def add(k, what):
        assert k not in keys, f"{what} shares its key with {keys[k]}"
        keys[k] = what

    for s in seeds:
        for name, tag in streams.TAGS.items():
            add(data(streams.root(s, tag)), ("root", name, s))
        noise_tags = (streams.NOISE, streams.HOLDOUT_NOISE, streams.ESTIMATE_NOISE, streams.SENSITIVITY_NOISE)
        for tag in noise_tags:
            for i, k in enumerate(np.asarray(jax.random.key_data(fold(streams.root_data(s, tag), ids)))):
                add((int(k[0]), int(k[1])), ("noise", tag, s, i))
        for tag in (streams.AXES, streams.HOLDOUT_AXES):
            for path in paths:
                root = np.asarray(jax.random.key_data(streams.axis_root(s, path, tag)))
                add((int(root[0]), int(root[1])), ("axis root", tag, path, s))
                for i, k in enumerate(np.asarray(jax.random.key_data(fold(root, ids)))):
                    add((int(k[0]), int(k[1])), ("axis", tag, path, s, i))
    assert len(keys) == len(seeds) * (len(streams.TAGS) + 4 * 128 + 2 * 2 * 129)


def test_a_root_is_the_threefry_hash_of_its_tag():
    """root(seed, tag) = Threefry-2x32-20 of the counter (0, tag) under the key (0, seed): the cipher
    tests/test_noise.py checks; the tags are the documented constants."""
    assert streams.TAGS == {
        "noise": 1,
        "axes": 2,
        "holdout_noise": 3,
        "holdout_axes": 4,
        "falsify_random": 5,
        "probability": 6,
        "estimate_noise": 7,
        "sensitivity_noise": 8,
        "sensitivity_design": 9,
    }
    for seed in (0, 9, 2**32 - 1):
        for tag in streams.TAGS.values():
            w = threefry2x32(np.uint32(0), np.uint32(seed), np.uint32(0), np.uint32(tag))
            assert data(streams.root(seed, tag)) == (int(w[0]), int(w[1]))


def test_the_numpy_hash_and_roots_are_jaxs():
    """The host-side hash (streams.threefry2x32_numpy: a sweep's axis draws and every root, so that
    they never queue behind running kernels) gives JAX's words: the cipher on random counters and
    keys, ``fold_in``, every role's root and an axis root, for seeds at the range's ends."""
    w = np.random.default_rng(1).integers(0, 2**32, (4, 4096), dtype=np.uint64).astype(np.uint32)
    for ours, theirs in zip(streams.threefry2x32_numpy(*w), threefry2x32(*w)):
        np.testing.assert_array_equal(ours, np.asarray(theirs))
    for seed in (0, 9, 2**31, 2**32 - 1):
        for tag in streams.TAGS.values():
            assert tuple(int(v) for v in streams.root_data(seed, tag)) == data(streams.root(seed, tag))
        k = streams.root_data(seed, 1)
        ids = np.array([0, 1, 77, 2**31 + 5], dtype=np.uint32)
        folded = np.stack(streams.fold_in_numpy(k[0], k[1], ids), axis=1)
        expected = [data(streams.flight_key(seed, int(i))) for i in ids]
        assert [tuple(int(v) for v in row) for row in folded] == expected
        root = streams.axis_root_data(seed, "plant.mass_scale")
        assert tuple(int(v) for v in root) == data(streams.axis_root(seed, "plant.mass_scale"))


def test_the_engines_keys_are_the_noise_role():
    sw = sweep({"plant.mass_scale": {"uniform": [0.9, 1.1]}}, seed=3)
    for i in (0, 7):
        expected = data(streams.flight_key(3, i, streams.NOISE))
        assert data(parallel.flight_key(3, i)) == expected
        assert data(es.flight_setup(sw, "pid", i)[2]) == expected
    held = sweep({"plant.mass_scale": {"uniform": [0.9, 1.1]}}, seed=3, stream="holdout")
    assert data(es.flight_setup(held, "pid", 7)[2]) == data(streams.flight_key(3, 7, streams.HOLDOUT_NOISE))
    assert held.noise == streams.Stream(3, streams.HOLDOUT_NOISE) and sw.noise == streams.Stream(3)


def test_simulate_flies_a_sweep_flights_noise(monkeypatch):
    from mfsmc_jax.engine import flights

    seen = []
    monkeypatch.setattr(flights, "fly", lambda p, c, key, every: seen.append(data(key)))
    run_flight(None, None, 12, 4, flight=5)  # type: ignore[arg-type]
    run_flight(None, None, 12, 4)  # type: ignore[arg-type]
    assert seen == [data(parallel.flight_key(12, 5)), data(parallel.flight_key(12, 0))]


# --------------------------------------------------------------------------------------------
# Random-axis draws


def test_uniform_draws(draws):
    v = draws["plant.mass_scale"]
    assert v.dtype == np.float64 and 0.9 < v.min() and v.max() < 1.1
    assert stats.kstest(v, stats.uniform(0.9, 0.2).cdf).statistic < KS_CRIT
    sd = 0.2 / math.sqrt(12)
    assert abs(v.mean() - 1.0) < 4 * sd / math.sqrt(N)
    assert abs(v.std() - sd) < 4 * sd / math.sqrt(2 * N)


def test_normal_and_lognormal_draws(draws):
    for v, (mu, sigma) in ((draws["actuator.tau"], (0.25, 0.02)), (np.log(draws["plant.Ix"]), (-4.4, 0.3))):
        assert stats.kstest(v, stats.norm(mu, sigma).cdf).statistic < KS_CRIT
        assert abs(v.mean() - mu) < 4 * sigma / math.sqrt(N)
        assert abs(v.std() - sigma) < 4 * sigma / math.sqrt(2 * N)


def test_min_and_max_truncate_the_draws(draws):
    """Truncation, not clipping: no draw sits on a bound and the draws follow the normal
    truncated to [0, 0.007] (z in [-2, 1.5]); far-out truncations keep their precision."""
    v = draws["delay.input"]
    assert 0.0 < v.min() and v.max() < 0.007
    law = stats.truncnorm(-2.0, 1.5, loc=0.004, scale=0.002)
    assert stats.kstest(v, law.cdf).statistic < KS_CRIT
    u = (np.arange(1000) + 0.5) / 1000
    for ax, ref in (
        (Axis("x", "random", dist="normal", args=(0.0, 1.0), lo=6.0), stats.truncnorm(6.0, np.inf)),
        (Axis("x", "random", dist="normal", args=(0.0, 1.0), hi=-6.0), stats.truncnorm(-np.inf, -6.0)),
        (sweep({"plant.kt": {"lognormal": [-1.4, 0.3], "min": 0.2, "max": 0.3}}).random[0], None),
    ):
        q = ax.quantile(u)
        assert np.all((q >= ax.lo) & (q <= ax.hi))
        if ref is not None:
            np.testing.assert_allclose(q, ref.ppf(u), rtol=1e-9)
        else:
            lref = stats.truncnorm((np.log(0.2) + 1.4) / 0.3, (np.log(0.3) + 1.4) / 0.3, loc=-1.4, scale=0.3)
            np.testing.assert_allclose(np.log(q), lref.ppf(u), rtol=1e-9)


def test_bounds_far_out_lognormals_and_malformed_bounds():
    """A truncation far in the upper tail keeps its mass (survival form), a lognormal needs no
    min on a positive parameter, and a bound that is not a finite number is one ConfigError."""
    far = Axis("x", "random", dist="normal", args=(0.0, 1.0), lo=8.0, hi=8.5)
    assert far.mass() == pytest.approx(stats.norm.sf(8.0) - stats.norm.sf(8.5), rel=1e-9)
    assert sweep({"plant.kt": {"lognormal": [-1.4, 0.3]}}).random[0].dist == "lognormal"
    for bad in ("abc", [1], True, math.inf):
        with pytest.raises(ConfigError, match="min a finite number"):
            sweep({"actuator.tau": {"normal": [0.25, 0.02], "min": bad}})


def test_bounds_that_leave_no_probability_are_refused():
    for spec in (
        {"normal": [0.0, 1.0], "min": 40.0},
        {"uniform": [0.0, 1.0], "min": 2.0},
        {"lognormal": [0.0, 1.0], "max": -1.0},
    ):
        with pytest.raises(ConfigError, match="plant.kt"):
            sweep({"plant.kt": spec})


def test_axes_are_independent_of_each_other(draws):
    a, b = draws["plant.mass_scale"], draws["actuator.tau"]
    assert abs(np.corrcoef(a, b)[0, 1]) < 4 / math.sqrt(N)


def test_draws_do_not_depend_on_chunking_other_axes_or_jax_flags(draws):
    ids = np.arange(N)
    for part in (ids[:3], ids[9_999:10_013], ids[::-1][:50]):
        got = es.random_values(sweep(), part)
        for path, v in got.items():
            np.testing.assert_array_equal(v, draws[path][part])
    alone = es.random_values(sweep({"actuator.tau": RANDOM["actuator.tau"]}), ids[:100])
    np.testing.assert_array_equal(alone["actuator.tau"], draws["actuator.tau"][:100])
    flag = jax.config.jax_threefry_partitionable
    try:
        jax.config.update("jax_threefry_partitionable", not flag)
        flipped = es.random_values(sweep(), ids[:100])
    finally:
        jax.config.update("jax_threefry_partitionable", flag)
    for path, v in flipped.items():
        np.testing.assert_array_equal(v, draws[path][:100])
    key = data(streams.flight_key(5, 3))
    impl = jax.config.jax_default_prng_impl
    try:
        jax.config.update("jax_default_prng_impl", "rbg")  # the default key type changes
        other = es.random_values(sweep(), ids[:100])
        other_key = data(streams.flight_key(5, 3))
    finally:
        jax.config.update("jax_default_prng_impl", impl)
    assert other_key == key
    for path, v in other.items():
        np.testing.assert_array_equal(v, draws[path][:100])


def test_held_out_and_other_seeds_draw_other_values(draws):
    for other in (sweep(stream="holdout"), sweep(seed=6)):
        v = es.random_values(other, np.arange(100))["plant.mass_scale"]
        assert not np.any(v == draws["plant.mass_scale"][:100])


def test_unit_uniform_is_exact_and_open():
    top = np.uint32(2**32 - 1)
    u = streams.unit_uniform(np.array([0, top], dtype=np.uint32), np.array([0, top], dtype=np.uint32))
    assert u[0] == 0.5 / 2**52 and u[1] == 1 - 0.5 / 2**52
    assert np.all(np.isfinite(streams.standard_normal(u))) and streams.standard_normal(0.5) == 0.0


# --------------------------------------------------------------------------------------------
# Seed bounds


@pytest.mark.parametrize("seed", [-1, 2**32, 1.5, True])
def test_sweep_seed_out_of_range_is_refused(seed):
    raw = {"sweep": {"controllers": ["pid"], "seed": seed}}
    with pytest.raises(ConfigError) as e:
        sweep_from_table(raw)
    assert str(e.value).startswith("sweep.seed = ") and "allowed: an integer in [0, 4294967295]" in str(
        e.value
    )


def test_the_largest_seed_is_allowed():
    sw = sweep_from_table({"sweep": {"controllers": ["pid"], "seed": 2**32 - 1}})
    assert sw.seed == streams.MAX_SEED and data(parallel.flight_key(sw.seed, 0))


@pytest.mark.parametrize("command", ["tune", "falsify"])
def test_seed_options_out_of_range_exit_2(command, capsys, tmp_path):
    example = {"tune": "sweeps/tune_pid_roll.toml", "falsify": "sweeps/falsify_pid_delay.toml"}[command]
    argv = [command, example, "--controller", "pid", "--seed", str(2**32), "--out", str(tmp_path / "o")]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and "--seed" in err[0] and "4294967295" in err[0]
