"""The score's quality check (:mod:`mfsmc_jax.analysis.score_check`) on limit states whose answer
is known: a score whose levels rise toward the failures (the half-space scored by its distance,
under crude draws and under importance weights) is not poor; one whose levels below the event
are a noise term flat in the parameters (the simulator's distracted score in its worst form) is,
and its share sits near the flat trend's ``rho``; and the engine turns a poor score into a reason
only for the methods that followed the score."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy.special import ndtri

from mfsmc_jax.analysis import rare
from mfsmc_jax.analysis.score_check import POOR_SHARE, score_share
from mfsmc_jax.engine.estimate import check_score

P = 1e-2
B = np.sqrt(2) * float(ndtri(1 - P))  # z1 + z2 > B: P(failure) = 1e-2


def table(z: np.ndarray, e: np.ndarray, weight: np.ndarray, nesting: bool) -> pd.DataFrame:
    fail = z[:, 0] + z[:, 1] > B
    below = np.hypot(np.maximum(z[:, 0] + z[:, 1], 0) / B, 0.3 * np.abs(e)) if nesting else 0.3 * np.abs(e)
    score = np.where(fail, np.maximum(below, 1.0), np.minimum(below, rare.ALMOST))
    return pd.DataFrame({"z0": z[:, 0], "z1": z[:, 1], "score": score, "failed": fail, "weight": weight})


@pytest.fixture(scope="module")
def draws():
    rng = np.random.default_rng(20261225)
    return rng.standard_normal((20_000, 2)), rng.standard_normal(20_000)


def test_a_score_that_leads_to_the_failures_is_not_poor(draws):
    z, e = draws
    check = score_share(table(z, e, np.ones(len(z)), nesting=True), 2)
    assert check["judged"] and check["failures"] > 100
    assert check["share"] > 0.9 and not check["poor"]


def test_a_score_flat_below_the_event_is_poor_and_near_rho(draws):
    z, e = draws
    check = score_share(table(z, e, np.ones(len(z)), nesting=False), 2)
    assert check["judged"] and check["poor"]
    assert check["share"] < 0.3  # a flat trend: the top 10% of it holds about 10% of the failures


def test_importance_weights_estimate_the_prior_share(draws):
    """Draws from N((1.5, 1.5), I) weighted phi / q: the same verdicts as under the prior."""
    z, e = draws
    shift = np.array([1.5, 1.5])
    zq = z + shift
    w = np.exp(-0.5 * np.sum(zq**2, axis=1) + 0.5 * np.sum(z**2, axis=1))
    good = score_share(table(zq, e, w, nesting=True), 2)
    flat = score_share(table(zq, e, w, nesting=False), 2)
    assert good["failures"] > 2000 and good["share"] > 0.9 and not good["poor"]
    assert flat["poor"] and flat["share"] < POOR_SHARE


def test_too_few_failures_are_not_judged(draws):
    z, e = draws
    check = score_share(table(z[:400], e[:400], np.ones(400), nesting=False), 2)
    assert check["failures"] < rare.MIN_FAILURES and not check["judged"] and check["share"] is None
    assert not check["poor"]


def test_subset_is_read_on_its_prior_level_only(draws):
    z, e = draws
    rows = table(z, e, np.full(len(z), np.nan), nesting=False)
    rows["level"] = np.where(np.arange(len(z)) < 10_000, 0, 1)
    rows.loc[rows["level"] == 1, "failed"] = True  # chains' flights: never read
    check = score_share(rows, 2)
    prior = score_share(table(z[:10_000], e[:10_000], np.ones(10_000), nesting=False), 2)
    assert check["failures"] == prior["failures"] and check["share"] == pytest.approx(prior["share"])


@pytest.mark.parametrize(
    "method, info, reason",
    [("importance", {}, True), ("crude", {}, False), ("mixture", {"stage": "crude after the pilot"}, False)],
)
def test_the_reason_only_where_the_method_followed_the_score(draws, method, info, reason):
    z, e = draws
    est = rare.Estimate(P, 0.8 * P, 1.2 * P, 0.1, len(z), method, info=dict(info))
    check_score(est, table(z, e, np.ones(len(z)), nesting=False), 2)
    assert est.info["score_check"]["poor"]
    assert any(r.startswith("a poor score") for r in est.reasons) is reason
