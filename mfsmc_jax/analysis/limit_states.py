"""Analytic limit states with exact failure probabilities: the cases on which the estimators of
:mod:`mfsmc_jax.analysis.rare` are validated (``benchmarks/reliability_validation.py``, its pass
rules :func:`coverage_band` and :data:`MEAN_TOLERANCE`).

Each case is a score ``s(z, ids)`` over ``z ~ N(0, I_d)`` (``(n, d)``, float64) and the noise ids
``(n,)`` that :class:`~mfsmc_jax.analysis.rare.Recorder` hands out, with the failure event
``s >= 1`` (:data:`~mfsmc_jax.analysis.rare.THRESHOLD`); the score is a continuous distance to
failure whose level sets ``s >= b`` nest toward the event (what subset simulation's levels and the
cross-entropy method's elites need). ``truth`` is ``P(s >= 1)`` in closed form or by adaptive
quadrature (``scipy.integrate.quad`` to a relative error far below the Monte Carlo errors judged).

========================  ===  ===============================================  ==============
case                      d    failure                                          P(failure)
========================  ===  ===============================================  ==============
``plane_1e-3/5/7``        2    ``z1 + z2 >= sqrt(2) beta``                      ``Phi(-beta)``
``parabola``              2    ``z2 >= beta - kappa z1^2 / 2`` (beta 3.7,       quadrature
                               kappa 0.2: FORM's ``Phi(-beta)`` is half of P)
``two_regions``           2    ``z1 >= b_A`` (70% of P) or ``z1 <= -b_B``       ``1e-4``
                               (30%): one region found is 30% or 70% low
``four_branch``           2    Au & Beck's series system (k = 7), in rotated    quadrature
                               ``u = (z1 + z2)/sqrt 2``, ``v = (z1 - z2)/sqrt 2``:  (2.22e-3)
                               ``|u| >= 3 + 0.2 v^2`` or ``|v| >= k / 2``
``linear_10``, ``_50``    d    ``sum z_i >= sqrt(d) beta``                      ``1e-4``
``noisy``                 2    ``z1 + z2 + e >= b``, ``e ~ N(0, 1)`` drawn from  ``1e-4``
                               the evaluation's noise id: ``P(fail | z) =
                               Phi(z1 + z2 - b)``, smooth in (0, 1)
========================  ===  ===============================================  ==============

The noise of ``noisy`` is a standard normal per evaluation id under a key of the replicate's own
(:func:`noise`, the key ``streams.root_data(seed, ESTIMATE_NOISE)`` as the command derives its
flights' noise keys from ``--seed``): every replicate draws its own noise, so a coverage over
replicates is over the noise too, not over one frozen noise sequence.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np
from scipy import integrate
from scipy.special import ndtr, ndtri

from mfsmc_jax import streams

Score = Callable[[np.ndarray, np.ndarray], np.ndarray]

NOMINAL = 0.95  # the intervals' nominal coverage
SIGMAS = 3.0  # the pass band: coverage within this many binomial standard errors of NOMINAL
MEAN_TOLERANCE = 0.10  # the pass rule of the mean estimate: |mean / truth - 1| <= this
REPLICATES = 200  # per (method, case), each its own seed and its own noise


def coverage_band(replicates: int, nominal: float = NOMINAL, sigmas: float = SIGMAS) -> tuple[float, float]:
    """``nominal -+ sigmas sqrt(nominal (1 - nominal) / R)``, clipped to [0, 1]: the coverages of
    ``R`` replicates that a method of true coverage ``nominal`` gives with probability about
    0.997 (``R = 200``: [0.904, 0.996])."""
    se = math.sqrt(nominal * (1 - nominal) / replicates)
    return max(0.0, nominal - sigmas * se), min(1.0, nominal + sigmas * se)


def noise(ids: np.ndarray, key: tuple[int, int]) -> np.ndarray:
    """A standard normal per evaluation id under ``key``: Threefry-2x32 of the counter
    ``(id, 0)``, :func:`~mfsmc_jax.streams.unit_uniform`, :func:`~mfsmc_jax.streams.standard_normal`."""
    w1, w2 = streams.threefry2x32_numpy(
        np.uint32(key[0]), np.uint32(key[1]), np.asarray(ids, dtype=np.uint32), np.uint32(0)
    )
    return streams.standard_normal(streams.unit_uniform(w1, w2))


def noise_key(seed: int) -> tuple[int, int]:
    """The noise key of replicate ``seed``: the estimate-noise root of the seed (tag 7)."""
    k = streams.root_data(seed, streams.ESTIMATE_NOISE)
    return int(k[0]), int(k[1])


@dataclasses.dataclass(frozen=True)
class Case:
    """One limit state: ``name``, dimension ``d``, exact ``truth``, ``make(key) -> score`` (the
    noise key of the replicate; cases without noise ignore it), a one-line ``text``; a noisy
    case's ``expanded`` score has the noise as input ``d + 1`` (the same P, for tools that take a
    deterministic function)."""

    name: str
    d: int
    truth: float
    make: Callable[[tuple[int, int]], Score]
    text: str
    noisy: bool = False
    # a noisy case's deterministic equivalent in d + 1 dimensions (the noise as the last input)
    expanded: Score | None = None


def _plane(p: float) -> Case:
    beta = float(-ndtri(p))
    b = math.sqrt(2.0) * beta
    return Case(
        f"plane_{p:.0e}".replace("e-0", "e-"),
        2,
        float(ndtr(-beta)),
        lambda key: lambda z, ids: (z[:, 0] + z[:, 1]) / b,
        f"z1 + z2 >= {b:.4f} (a half-space)",
    )


PARABOLA_BETA, PARABOLA_KAPPA = 3.7, 0.2


def parabola_truth(beta: float = PARABOLA_BETA, kappa: float = PARABOLA_KAPPA) -> float:
    """``P(z2 >= beta - kappa z1^2 / 2) = int phi(t) Phi(kappa t^2 / 2 - beta) dt``."""
    f = lambda t: math.exp(-0.5 * t * t) / math.sqrt(2 * math.pi) * float(ndtr(kappa * t * t / 2 - beta))  # noqa: E731
    value, _ = integrate.quad(f, -np.inf, np.inf, epsabs=0.0, epsrel=1e-12, limit=200)
    return float(value)


def _parabola() -> Case:
    beta, kappa = PARABOLA_BETA, PARABOLA_KAPPA
    return Case(
        "parabola",
        2,
        parabola_truth(),
        lambda key: lambda z, ids: (z[:, 1] + 0.5 * kappa * z[:, 0] ** 2) / beta,
        f"z2 >= {beta} - {kappa} z1^2 / 2 (curved; FORM: Phi(-{beta}) = {float(ndtr(-beta)):.3g})",
    )


TWO_REGIONS_P, TWO_REGIONS_SHARE = 1e-4, 0.7


def _two_regions() -> Case:
    p, share = TWO_REGIONS_P, TWO_REGIONS_SHARE
    b_a, b_b = float(-ndtri(share * p)), float(-ndtri((1 - share) * p))
    return Case(
        "two_regions",
        2,
        float(ndtr(-b_a) + ndtr(-b_b)),
        lambda key: lambda z, ids: np.maximum(z[:, 0] / b_a, -z[:, 0] / b_b),
        f"z1 >= {b_a:.4f} (70%) or z1 <= -{b_b:.4f} (30%)",
    )


FOUR_BRANCH_K = 7.0


def four_branch_truth(k: float = FOUR_BRANCH_K) -> float:
    """``P(|v| >= k/2) + int_{|v| < k/2} phi(v) 2 Phi(-(3 + 0.2 v^2)) dv`` (``u``, ``v``
    independent standard normals)."""
    f = lambda v: math.exp(-0.5 * v * v) / math.sqrt(2 * math.pi) * 2 * float(ndtr(-(3 + 0.2 * v * v)))  # noqa: E731
    inner, _ = integrate.quad(f, -k / 2, k / 2, epsabs=0.0, epsrel=1e-12, limit=200)
    return float(2 * ndtr(-k / 2) + inner)


def _four_branch() -> Case:
    k = FOUR_BRANCH_K

    def score(z: np.ndarray, ids: np.ndarray) -> np.ndarray:
        u = (z[:, 0] + z[:, 1]) / math.sqrt(2.0)
        v = (z[:, 0] - z[:, 1]) / math.sqrt(2.0)
        return np.maximum(np.abs(u) / (3 + 0.2 * v * v), np.abs(v) / (k / 2))

    return Case(
        "four_branch",
        2,
        four_branch_truth(),
        lambda key: score,
        f"Au & Beck's four-branch series system, k = {k:g}",
    )


LINEAR_P = 1e-4


def _linear(d: int) -> Case:
    beta = float(-ndtri(LINEAR_P))
    b = math.sqrt(d) * beta
    return Case(
        f"linear_{d}",
        d,
        float(ndtr(-beta)),
        lambda key: lambda z, ids: np.sum(z, axis=1) / b,
        f"sum of {d} z_i >= {b:.4f}",
    )


NOISY_P, NOISY_SIGMA = 1e-4, 1.0


def _noisy() -> Case:
    p, sigma = NOISY_P, NOISY_SIGMA
    b = math.sqrt(2 + sigma**2) * float(-ndtri(p))
    return Case(
        "noisy",
        2,
        float(ndtr(-b / math.sqrt(2 + sigma**2))),
        lambda key: lambda z, ids: (z[:, 0] + z[:, 1] + sigma * noise(ids, key)) / b,
        f"z1 + z2 + {sigma:g} e >= {b:.4f}, e ~ N(0, 1) per evaluation (P(fail | z) in (0, 1))",
        noisy=True,
        expanded=lambda z, ids: (z[:, 0] + z[:, 1] + sigma * z[:, 2]) / b,
    )


def cases() -> dict[str, Case]:
    """Every case by name, in the table's order."""
    out = [_plane(1e-3), _plane(1e-5), _plane(1e-7), _parabola(), _two_regions(), _four_branch()]
    out += [_linear(10), _linear(50), _noisy()]
    return {c.name: c for c in out}
