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
