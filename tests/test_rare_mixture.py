"""The default estimator (:mod:`mfsmc_jax.analysis.rare_mixture`) on cheap analytic limit states
with known probabilities, its trust reasons, its replay, and the config's default.

Pass rules, fixed before any of these ran: coverage of the 95% intervals over ``R`` seeded
replicates at least ``0.95 - 3 sqrt(0.95 0.05 / R)`` (nominal minus three standard errors); the
mean estimate within 10% of the truth; every replicate its own sampler key and its own noise
stream. The cases are not the validation cases (``benchmarks/``) nor the tuning cases
(``benchmarks/rare_mixture_dev.py``): other probabilities and geometries.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.special import ndtri

from mfsmc_jax import streams
from mfsmc_jax.analysis import rare
from mfsmc_jax.analysis.rare_mixture import fit_mixture
from mfsmc_jax.config import estimate as ecfg

R = 60
FLOOR = 0.95 - 3 * math.sqrt(0.95 * 0.05 / R)  # 0.866


def noise(rep: int, ids: np.ndarray) -> np.ndarray:
    w1, w2 = streams.threefry2x32_numpy(rep + 77, 5, np.asarray(ids, dtype=np.uint32), 0)
    return streams.standard_normal(streams.unit_uniform(w1, w2))


def opposite_sides(p: float, share: float):
    """``z1 > b1`` (a share ``share`` of p) or ``z1 < -b2`` (the rest), 2-D: two disjoint
    regions no single Gaussian covers."""
    b1, b2 = float(ndtri(1 - share * p)), float(ndtri(1 - (1 - share) * p))
    return lambda rep: lambda z, ids: np.maximum(z[:, 0] / b1, -z[:, 0] / b2)


def noisy_line(p: float, sigma: float):
    """``(z1 - z2) / sqrt 2 + sigma e > b``: P(fail | z) smooth in (0, 1)."""
    b = math.sqrt(1 + sigma**2) * float(ndtri(1 - p))
    return lambda rep: lambda z, ids: ((z[:, 0] - z[:, 1]) / math.sqrt(2) + sigma * noise(rep, ids)) / b


def replicate(make, p: float, method: str = "mixture", reps: int = R, **kw):
    out = []
    for rep in range(reps):
        rec = rare.Recorder(make(rep), 2)
        out.append(rare.estimate(method, rec, rare.Draws(rep, 31), target_cov=0.15, **kw))
    ps = np.array([e.p for e in out])
    cover = float(np.mean([e.ci_low <= p <= e.ci_high for e in out]))
    return out, cover, float(np.mean(ps) / p)


def test_two_regions_the_mixture_finds_both():
    p = 1e-3
    est, cover, mean = replicate(opposite_sides(p, 0.65), p, budget=20000)
    assert cover >= FLOOR and abs(mean - 1) <= 0.1, (cover, mean)
    # the final proposal has a component on each side in most replicates (a wide single Gaussian
    # centred between them would be unbiased too, but spends most of its flights between them)
    both = [
        any(m[0] > 2 for m in e.info["proposal"]["means"])
        and any(m[0] < -2 for m in e.info["proposal"]["means"])
        for e in est
    ]
    assert np.mean(both) >= 0.9, np.mean(both)


def test_a_noisy_indicator_covers():
    p = 5e-4
    est, cover, mean = replicate(noisy_line(p, 0.7), p, budget=20000)
    assert cover >= FLOOR and abs(mean - 1) <= 0.1, (cover, mean)


def test_the_pilot_picks_crude_where_crude_is_cheap():
    p = 3e-2
    est, cover, mean = replicate(lambda rep: lambda z, ids: z[:, 0] / float(ndtri(1 - p)), p, budget=20000)
    assert all(e.info.get("stage") == "crude after the pilot" for e in est)
    assert cover >= FLOOR and abs(mean - 1) <= 0.1, (cover, mean)


def test_a_budget_that_cannot_reach_the_probability_is_marked_untrustworthy():
    b = float(ndtri(1 - 1e-8))
    rec = rare.Recorder(lambda z, ids: z[:, 0] / b, 2)
    e = rare.estimate("mixture", rec, rare.Draws(1, 2), budget=3000, target_cov=0.15)
    assert e.reasons and not e.trustworthy
    rec = rare.Recorder(lambda z, ids: np.full(len(z), 0.5), 2)  # nothing ever fails
    e = rare.estimate("mixture", rec, rare.Draws(1, 2), budget=3000, target_cov=0.15)
    assert not e.trustworthy and any("never reached" in r for r in e.reasons)
    assert e.p == 0 and e.ci_high == 1.0


def test_replay_from_the_recorded_scores_is_bit_for_bit():
    make = noisy_line(2e-3, 0.7)
    rec = rare.Recorder(make(0), 2)
    first = rare.estimate("mixture", rec, rare.Draws(4, 5), budget=8000, target_cov=0.1)
    t = rec.table()
    half = t[t["id"] < first.flights // 2]
    calls = []

    def counting(z, ids):
        calls.append(len(ids))
        return make(0)(z, ids)

    rec2 = rare.Recorder(counting, 2, cache=dict(zip(half["id"], half["score"])))
    again = rare.estimate("mixture", rec2, rare.Draws(4, 5), budget=8000, target_cov=0.1)
    assert (again.p, again.ci_low, again.ci_high, again.flights) == (
        first.p,
        first.ci_low,
        first.ci_high,
        first.flights,
    )
    assert sum(calls) <= first.flights - len(half) + 1000  # the replayed batches not re-evaluated
    np.testing.assert_array_equal(rec2.table()["score"], t["score"])


def test_the_mixture_fit_separates_two_clusters():
    rng = np.random.default_rng(0)
    z = np.vstack([rng.normal([4, 0], 0.5, (300, 2)), rng.normal([-3, 3], 0.5, (100, 2))])
    mix = fit_mixture(z, np.ones(len(z)), 4, 1.0, 0.1)
    assert len(mix.pi) == 2
    order = np.argsort(-mix.pi)
    np.testing.assert_allclose(mix.pi[order], [0.75, 0.25], atol=0.02)
    np.testing.assert_allclose(mix.mu[order], [[4, 0], [-3, 3]], atol=0.15)
    # covariances floored at the prior's (std 1 >= the clusters' 0.5)
    assert np.allclose(np.einsum("kij,kij->ki", mix.chol, mix.chol), 1.0, atol=1e-6)
    assert np.all(mix.weights(z) <= 1 / 0.1 + 1e-9)


def test_the_default_method_needs_no_estimate_table():
    raw = {"sweep": {"random": {"plant.mass_scale": {"normal": [1.0, 0.05], "min": 0.8, "max": 1.2}}}}
    job = ecfg.estimate_from_table(raw, "pid")
    assert job.method == "mixture" == rare.METHODS[0]
    s = job.method_settings()
    assert s["n"] == 1000 and s["components"] == 4 and "min_ess" not in s
    assert (
        ecfg.estimate_from_table({**raw, "estimate": {"min_ess": 50}}, "pid").method_settings()["min_ess"]
        == 50
    )


@pytest.mark.parametrize("bad", [0, 1.5, "two"])
def test_components_must_be_a_positive_integer(bad):
    raw = {
        "sweep": {"random": {"plant.mass_scale": {"normal": [1.0, 0.05], "min": 0.8, "max": 1.2}}},
        "estimate": {"components": bad},
    }
    with pytest.raises(ecfg.ConfigError, match="estimate.components"):
        ecfg.estimate_from_table(raw, "pid")
