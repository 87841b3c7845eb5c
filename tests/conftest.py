"""Shared fixtures of the flight-core validation tests.

* ``x64``: run one test in float64 (``jax.enable_x64``), for the tests whose reference is sharper
  than float32 round-off (convergence orders, exact delays, differentiator accuracy).
* ``rng``: a seeded NumPy generator; the seed is printed so a failure can be replayed.
* ``flight_config`` / ``fly``: ONE closed-loop configuration (15 s at 400 Hz, every tick traced)
  shared by every test file, so ``simulate_jit`` compiles once per session and each flight then
  costs about 0.3 s.

Under ``CI=true`` a skipped test fails the run (the hooks of ``tests/ci_skips.py``).
"""

from __future__ import annotations

import jax
import numpy as np
import pytest
from ci_skips import pytest_make_collect_report, pytest_runtest_makereport  # noqa: F401 - hooks

import mfsmc_jax as mj

SEED = 20180112  # the seed of every random draw in these tests (numpy and jax)

# 15 s: long enough to cover one period (10.75 s) of the slow roll/pitch ringing of the PID loop
# (see tests/test_closed_loop.py) after the 1 s complementary-filter transient.
FLIGHT_CONFIG = mj.SimConfig(duration=15.0)


def pytest_collection_modifyitems(config, items):
    """Files holding slow tests run first, each file's tests in their order: pytest-xdist hands
    out whole files in collection order (``--dist loadfile --no-loadscope-reorder``, see
    pyproject.toml), and a long file handed out late kept one worker busy alone at the end
    of the suite (notebooks: 50 s after the other worker had finished)."""
    slow_files = {item.path for item in items if item.get_closest_marker("slow")}
    items.sort(key=lambda item: item.path not in slow_files)  # stable: files stay together


@pytest.fixture(scope="session", autouse=True)
def private_cache(tmp_path_factory):
    """Sweeps record this machine's speed in the cache folder: keep the tests' records out of the
    user's ~/.cache (tests that need their own folder set MFSMC_JAX_CACHE themselves)."""
    import os

    folder = tmp_path_factory.mktemp("mfsmc_cache")
    old = os.environ.get("MFSMC_JAX_CACHE")
    os.environ["MFSMC_JAX_CACHE"] = str(folder)
    yield folder
    if old is None:
        os.environ.pop("MFSMC_JAX_CACHE", None)
    else:
        os.environ["MFSMC_JAX_CACHE"] = old


@pytest.fixture
def x64():
    """Enable float64 for the duration of one test (restored afterwards)."""
    with jax.enable_x64(True):
        yield


@pytest.fixture
def rng():
    print(f"numpy seed = {SEED}")
    return np.random.default_rng(SEED)


@pytest.fixture(scope="session")
def flight_config() -> mj.SimConfig:
    return FLIGHT_CONFIG


@pytest.fixture(scope="session")
def fly(flight_config):
    """``fly(params, seed) -> (metrics dict, trace columns dict)`` as NumPy arrays, memoised.

    Every tick is traced (``trace_every=1``), so the columns are the signals at t_k = k T. Call
    it outside the ``x64`` fixture (e.g. from a module fixture) to get the float32 flight that
    the other tests share.
    """
    cache: dict = {}

    def run(params: mj.Params, seed: int = 0):
        leaves = tuple(float(v) for v in jax.tree.leaves(params))
        dtype = str(jax.numpy.zeros(()).dtype)  # float64 inside an x64 context
        key = (leaves, jax.tree.structure(params), seed, dtype)
        if key not in cache:
            print(f"flight seed = {seed}")
            res = mj.simulate_jit(params, jax.random.PRNGKey(seed), flight_config, trace_every=1)
            m = {k: np.asarray(v) for k, v in res.metrics._asdict().items()}
            cols = {k: np.asarray(v) for k, v in mj.trace_columns(res.trace).items()}
            cache[key] = (m, cols)
        return cache[key]

    return run


@pytest.fixture(scope="session")
def roll_reference():
    """The independent python-control model of the roll loop (``tests/roll_loop_reference.py``)."""
    import roll_loop_reference

    return roll_loop_reference
