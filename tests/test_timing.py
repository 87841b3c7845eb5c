"""This machine's measured speed (engine/timing.py): records, lookups by chunk size, estimates."""

from __future__ import annotations

import json

import pytest

from mfsmc_jax.engine import timing


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("MFSMC_JAX_CACHE", str(tmp_path))
    return tmp_path


def test_nothing_measured_gives_the_fallback_and_says_so(cache):
    est = timing.estimate({"pid": 4_000_000}, devices=2, chunk_size=512)
    assert est.guessed == ("pid",) and est.measured == ()
    expected = 4_000_000 / (timing.FALLBACK_TICKS_PER_S * 2) + timing.FALLBACK_COMPILE_S
    assert est.seconds == pytest.approx(expected)


def test_estimate_uses_the_rate_measured_nearest_the_chunk_size(cache):
    timing.record("pid", 50_000.0, 9.0, devices=2, chunk_size=20)  # a tiny batch: slow per tick
    timing.record("pid", 800_000.0, 11.0, devices=2, chunk_size=512)
    assert timing.lookup("pid", 16).ticks_per_s == 50_000.0
    assert timing.lookup("pid", 400).ticks_per_s == 800_000.0
    est = timing.estimate({"pid": 8_000_000, "hosm": 1_000}, devices=2, chunk_size=480)
    assert est.measured == ("pid",) and est.guessed == ("hosm",)
    pid = 8_000_000 / (800_000.0 * 2) + 11.0
    hosm = 1_000 / (timing.FALLBACK_TICKS_PER_S * 2) + timing.FALLBACK_COMPILE_S
    assert est.seconds == pytest.approx(pid + hosm)


def test_off_keeps_nothing_and_a_damaged_store_is_ignored(cache, monkeypatch):
    (cache / "rates.json").write_text("{ not json")
    assert timing.lookup("pid") is None
    timing.record("pid", 1e5, 1.0, devices=1, chunk_size=64)  # replaces the damaged file
    assert json.loads((cache / "rates.json").read_text())
    monkeypatch.setenv("MFSMC_JAX_CACHE", "off")
    assert timing.cache_dir() is None and timing.lookup("pid") is None
    timing.record("pid", 1e5, 1.0, devices=1, chunk_size=64)  # no error, nothing written


def test_a_load_from_the_cache_is_not_taken_for_a_compile(cache):
    """A run that loaded its kernel keeps the compile on record; an estimate charges the load
    only for a kernel this host has cached, the compile for any other."""
    timing.record("pid", 1e6, 9.0, devices=1, chunk_size=512, kernel="k1")  # compiled k1
    rate = timing.lookup("pid", 512)
    assert rate.compile_s == 9.0 and rate.load_s is None and rate.kernels == ("k1",)
    assert rate.setup_s("k1") == timing.FALLBACK_LOAD_S  # cached, no load timed yet
    timing.record("pid", 1e6, None, devices=1, chunk_size=512, load_s=1.5, kernel="k1")  # loaded k1
    rate = timing.lookup("pid", 512)
    assert rate.compile_s == 9.0 and rate.load_s == 1.5  # the load did not replace the compile
    ticks = {"pid": 2_000_000}
    assert timing.estimate(ticks, 2, 512, {"pid": "k1"}).seconds == pytest.approx(1.0 + 1.5)
    assert timing.estimate(ticks, 2, 512, {"pid": "k2"}).seconds == pytest.approx(1.0 + 9.0)
    timing.record(
        "pid", 1e6, 8.0, devices=1, chunk_size=512, load_s=1.2, kernel="k2"
    )  # loaded, compile known
    rate = timing.lookup("pid", 512)
    assert (rate.compile_s, rate.load_s, rate.kernels) == (8.0, 1.2, ("k1", "k2"))


def test_cache_watch_tells_a_load_from_a_compile(cache):
    import jax
    import jax.numpy as jnp
    from jax._src import compilation_cache

    from mfsmc_jax.runtime import enable_compilation_cache

    old = jax.config.jax_compilation_cache_dir
    try:
        compilation_cache.reset_cache()
        enable_compilation_cache()
        f = jax.jit(lambda x: jnp.sin(x) * 3.0 - 1.0)
        spec = jax.ShapeDtypeStruct((7,), jnp.float32)
        with timing.CacheWatch() as first:
            f.lower(spec).compile()
        jax.clear_caches()
        with timing.CacheWatch() as second:
            f.lower(spec).compile()
    finally:
        jax.config.update("jax_compilation_cache_dir", old)
        compilation_cache.reset_cache()
    assert first.misses == 1 and not first.loaded
    assert second.hits == 1 and second.loaded and second.original_s >= 0.0


def test_dry_run_names_the_laws_never_run_here(cache, tmp_path):
    from mfsmc_jax.engine import sweep

    path = tmp_path / "s.toml"
    path.write_text('[scenario]\nduration = 1.0\n[sweep]\ncontrollers = ["pid", "hosm"]\nseeds = 2\n')
    sw = sweep.load_sweep(path)
    text = sweep.dry_run_summary(sw, 4, 1)
    assert "no sweep of pid, hosm has run on this machine yet" in text
    timing.record(
        "pid", 1e6, 9.0, devices=1, chunk_size=2, kernel=sweep.kernel_digest(sw, "pid", 1, 2)
    )  # 2 flights a law
    text = sweep.dry_run_summary(sw, 4, 1)
    assert "measured here for pid; a rough figure for hosm" in text
    assert "kernels     : in the compile cache: pid; compiled: hosm" in text
