"""The held-out simulator cases' stored ground truth (``benchmarks/holdout_truth.json``, made by
``benchmarks/holdout.py truth`` from fixed-n crude runs): its intervals are the exact binomial
ones of its counts (recomputed here with scipy's beta quantiles), its totals the sums of its
runs, every run of a case flown by one build on its own seed outside the judge's 0-9, and every
case a file of ``sweeps/holdout/`` that has no ``[estimate]`` table (the defaults are judged)."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import pytest
from scipy import stats

ROOT = Path(__file__).resolve().parents[1]
STORED = json.loads((ROOT / "benchmarks" / "holdout_truth.json").read_text())


@pytest.mark.parametrize("case", sorted(STORED["cases"]))
def test_the_stored_truth_is_the_exact_interval_of_its_counts(case):
    row = STORED["cases"][case]
    k, n = row["failures"], row["flights"]
    assert k == sum(r["failures"] for r in row["runs"]) and n == sum(r["flights"] for r in row["runs"])
    assert n > 0 and row["p"] == pytest.approx(k / n, rel=1e-12)
    lo = stats.beta.ppf(0.025, k, n - k + 1) if k > 0 else 0.0
    hi = stats.beta.ppf(0.975, k + 1, n - k) if k < n else 1.0
    assert row["ci_low"] == pytest.approx(lo, rel=1e-9) and row["ci_high"] == pytest.approx(hi, rel=1e-9)
    seeds = [r["seed"] for r in row["runs"]]
    assert len(set(seeds)) == len(seeds) and min(seeds) >= 10
    config = ROOT / row["config"]
    assert config.parent == ROOT / "sweeps" / "holdout" and "estimate" not in tomllib.loads(
        config.read_text()
    )
