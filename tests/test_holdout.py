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


JUDGE = json.loads((ROOT / "benchmarks" / "holdout_judge.json").read_text())


def test_the_judge_is_of_this_build_and_of_the_stored_truth():
    """The judge record (``benchmarks/holdout.py judge``) was made by this build's estimate
    command on every case, ten seeds each, with the stored truth: a changed default is judged
    again (the earlier record kept beside it)."""
    import sys

    from mfsmc_jax import runtime

    sys.path.insert(0, str(ROOT / "benchmarks"))
    import holdout

    assert JUDGE["build"]["digest"] == runtime.build_digest(holdout.JUDGE_MODULES, holdout.JUDGE_FILES)
    assert sorted(JUDGE["cases"]) == sorted(holdout.CASES) == sorted(STORED["cases"])
    for case in holdout.CASES:
        runs = [r for r in JUDGE["runs"] if r["case"] == case]
        assert sorted(r["seed"] for r in runs) == list(holdout.JUDGE_SEEDS)
        t = STORED["cases"][case]
        assert t["half_width"] <= holdout.TRUTH_MAX_HALF_WIDTH
        for r in runs:
            assert r["covers"] == (r["ci_low"] <= t["p"] <= r["ci_high"])
            assert r["misses"] == (r["ci_high"] < t["ci_low"] or r["ci_low"] > t["ci_high"])


def test_the_judge_rule_recounted_from_its_runs():
    """sweeps/holdout/README.md's rule, recounted here from the stored runs: among the runs that
    exit 0, at most 2 misses per case and 4 in all, each within +-35%; exit 3 exactly where the
    run gave reasons not to trust it."""
    runs = JUDGE["runs"]
    for r in runs:
        assert (r["exit"] == 0) == (r["trustworthy"] is True and not r["reasons"]), r
        assert r["exit"] in (0, 3)
    trusted = [r for r in runs if r["exit"] == 0]
    by_case = {c: [r for r in trusted if r["case"] == c] for c in JUDGE["cases"]}
    ok = all(sum(r["misses"] for r in rs) <= 2 for rs in by_case.values())
    ok &= sum(r["misses"] for r in trusted) <= 4 and all(
        r["p"] > 0 and r["half_width"] <= 0.35 for r in trusted
    )
    assert JUDGE["pass"] is ok is True


def test_the_stored_bound_on_any_sampler_over_the_parameters():
    """benchmarks/holdout_bound.json: the analytic noisy plane's exact ``R = (E sqrt(pi))^2 / p^2``
    recomputed here by the trapezoid rule over ``u = (z1 + z2) / sqrt 2`` (within 1e-6);
    every row's flights from its ``R`` as documented; ``1 <= R <= 1 / p`` (Cauchy-Schwarz) for the
    estimated simulator rows; and the docs' conclusion: for ESS 200, more flights than the goal
    at p1e-3 and p2e-4 at every fitted degree."""
    import math

    import numpy as np
    from scipy.special import ndtr, ndtri

    bound = json.loads((ROOT / "benchmarks" / "holdout_bound.json").read_text())
    c, m = bound["target_cov"], bound["min_ess"]
    u = np.linspace(-10.0, 15.0, 500_001)  # the trapezoid rule on a fine grid, not scipy's quad
    phi = np.exp(-u * u / 2) / math.sqrt(2 * math.pi)
    for name, p, sigma in (
        ("noisy 2-D sigma 1 2e-3 (tuning)", 2e-3, 1.0),
        ("noisy (validation, 1e-4)", 1e-4, 1.0),
    ):
        b = math.sqrt(2 + sigma**2) * float(ndtri(1 - p))
        e_sqrt = float(np.trapezoid(phi * np.sqrt(ndtr((math.sqrt(2) * u - b) / sigma)), u))
        assert bound["analytic_exact"][name]["R"] == pytest.approx(e_sqrt**2 / p**2, rel=1e-6)
    rows = [*bound["analytic_exact"].values(), *bound["simulator_estimated"].values()]
    for row in rows:
        assert row["flights_for_cov"] == pytest.approx((row["R"] - 1) / c**2)
        assert row["flights_for_ess"] == pytest.approx(m * row["R"])
    for case, row in bound["simulator_estimated"].items():
        assert (
            row["p"] == pytest.approx(STORED["cases"][case]["p"])
            and row["flights"] == STORED["cases"][case]["flights"]
        )
        for fit in row["by_degree"].values():
            assert 1 <= fit["R"] <= 1 / row["p"]
            if case in ("p1e-3", "p2e-4"):
                assert fit["flights_for_ess"] > row["budget"]
