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


@pytest.mark.slow  # 60 replicates: about a minute of CPU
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


@pytest.mark.slow  # 60 replicates: about a minute of CPU
def test_a_noisy_indicator_covers():
    p = 5e-4
    est, cover, mean = replicate(noisy_line(p, 0.7), p, budget=20000)
    assert cover >= FLOOR and abs(mean - 1) <= 0.1, (cover, mean)


@pytest.mark.slow  # 60 replicates: about a minute of CPU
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
    assert not e.trustworthy and any("never reached" in r for r in e.reasons), e.reasons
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


def test_crude_after_the_pilot_counts_only_its_fresh_draws():
    """The pilot (its first ``batch`` prior draws) only chooses ``N_2 = max(n, ceil(1.5 n_c))``:
    the estimate is ``k_2 / N_2`` over the flights after it, the pilot's flights not used."""
    from mfsmc_jax.analysis.rare_mixture import CRUDE_MARGIN

    p, c = 3e-2, 0.15
    b = float(ndtri(1 - p))
    rec = rare.Recorder(lambda z, ids: z[:, 0] / b, 2)
    e = rare.estimate("mixture", rec, rare.Draws(3, 4), budget=20000, target_cov=c)
    t = rec.table()
    stage = t["stage"].to_numpy()
    failed, used = t["failed"].to_numpy(dtype=bool), t["used"].to_numpy(dtype=bool)
    pilot, rest = stage == 0, stage > 0
    n, k0, k2 = int(pilot.sum()), int(failed[pilot].sum()), int(failed[rest].sum())
    n_2 = max(n, math.ceil(CRUDE_MARGIN * (1 - k0 / n) / (k0 / n * c**2)))
    assert e.info["stage"] == "crude after the pilot" and e.info["pilot_failures"] == k0
    assert e.info["fixed_n"] == n_2 == int(rest.sum()) and e.flights == n + n_2
    assert not used[pilot].any() and used[rest].all()
    assert e.p == k2 / n_2 and e.info["failures"] == k2


def _two_stage(
    p: float, margin: float, first: bool = False, n: int = 1000, c: float = 0.15, budget: int = 20000
):
    """Exact sums over the pilot's ``k0 ~ Bin(n, p)`` (the runs with k0 >= 10 that take the crude
    route) and the fresh draws' ``k2 ~ Bin(N_2, p)``: (mean estimate / p, P(c.o.v. <= c)).
    ``first``: the first version, ``N = max(n, min(budget, ceil(1.1 n_c)))`` flights in all, the
    pilot's counted, ``(k0 + k2) / N``."""
    from scipy import stats

    mass = mean = hit = 0.0
    for k0 in range(rare.MIN_FAILURES, n + 1):
        w = float(stats.binom.pmf(k0, n, p))
        p0 = k0 / n
        n_c = (1 - p0) / (p0 * c**2)
        if first:
            n_2, ok = max(n, min(budget, math.ceil(1.1 * n_c))) - n, n_c <= budget
        else:
            n_2 = max(n, math.ceil(margin * n_c))
            ok = n + n_2 <= budget
        if w < 1e-13 or not ok:
            continue
        k2 = np.arange(n_2 + 1)
        pk = stats.binom.pmf(k2, n_2, p)
        k, m = (k0 + k2, n + n_2) if first else (k2, n_2)
        cov = np.sqrt((1 - k / m) / np.maximum(k, 1))
        mass, mean, hit = mass + w, mean + w * float(pk @ (k / m)), hit + w * float(pk @ (cov <= c))
    return mean / mass / p, hit / mass


def test_the_two_stage_crude_is_unbiased_and_its_margin_reaches_the_target():
    """Exact binomial sums: the fresh draws alone are unbiased given the route; the first version
    (the pilot's flights counted in a total of 1.1 n_c) was biased up by more than 5% at 1e-2
    and reached the target in under half the runs at 1e-2 (under 80% at 2e-2); the margin 1.5
    reaches it in at least 80% of runs at p = 1e-2 to 0.1."""
    from mfsmc_jax.analysis.rare_mixture import CRUDE_MARGIN

    # exact sums, not samples: the bounds are the design's stated properties, written after the
    # sums were computed (1.5: 0.82-1.00; the first version: 1.068 and 0.42 at 1e-2, 0.75 at 2e-2)
    for p in (1e-2, 2e-2, 3e-2, 5e-2, 0.1):
        mean, hit = _two_stage(p, CRUDE_MARGIN)
        assert mean == pytest.approx(1.0, abs=1e-9) and hit >= 0.8, (p, mean, hit)
    assert _two_stage(1e-2, 1.1, first=True)[0] > 1.05
    assert _two_stage(1e-2, 1.1, first=True)[1] < 0.5 and _two_stage(2e-2, 1.1, first=True)[1] < 0.8
