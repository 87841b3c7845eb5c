"""The default estimator (``mixture``, :mod:`mfsmc_jax.analysis.rare_mixture`) on its TUNING
cases: the analytic limit states its settings were chosen on (not the validation cases of
``benchmarks/`` item 4, which it was not tuned on). Each replicate its own sampler key AND its
own noise stream (the noise of evaluation ``id`` under replicate ``r`` is Threefry of
``(r, id)``). Per case: coverage of the 95% interval, mean / truth, empirical c.o.v., median and
maximum flights, the share of runs marked untrustworthy, and the coverage among the trusted ones.

    python benchmarks/rare_mixture_dev.py --reps 200          # writes benchmarks/rare_mixture_dev.json
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
from scipy.special import ndtr, ndtri

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from mfsmc_jax import streams  # noqa: E402
from mfsmc_jax.analysis import rare  # noqa: E402


def noise(rep: int, ids: np.ndarray) -> np.ndarray:
    """A standard normal per (replicate, evaluation id): each replicate its own noise stream."""
    w1, w2 = streams.threefry2x32_numpy(rep + 1000, 17, np.asarray(ids, dtype=np.uint32), 0)
    return streams.standard_normal(streams.unit_uniform(w1, w2))


def half_space(p: float):
    """``z1 + z2 > b`` in 2-D, ``P = p``."""
    b = math.sqrt(2) * float(ndtri(1 - p))
    return 2, p, lambda rep: lambda z, ids: (z[:, 0] + z[:, 1]) / b


def linear5(p: float):
    """``sum z / sqrt 5 > beta`` in 5-D."""
    beta = float(ndtri(1 - p))
    return 5, p, lambda rep: lambda z, ids: np.sum(z, axis=1) / math.sqrt(5) / beta


def two_regions(p: float, share: float):
    """3-D, ``z1 > b1`` (share ``share`` of p) or ``(z2 + z3) / sqrt 2 < -b2`` (the rest); the
    regions are disjoint up to ``P(both)`` (counted in the truth). Score: the larger of the two
    normalised distances."""
    b1 = float(ndtri(1 - share * p))
    b2 = float(ndtri(1 - (1 - share) * p))
    truth = 1 - (1 - share * p) * (1 - (1 - share) * p)  # independent directions

    def make(rep):
        return lambda z, ids: np.maximum(z[:, 0] / b1, -(z[:, 1] + z[:, 2]) / math.sqrt(2) / b2)

    return 3, truth, make


def noisy(p: float, sigma: float):
    """``z1 + z2 + sigma e > b``: the indicator random given z (P(fail | z) smooth)."""
    b = math.sqrt(2 + sigma**2) * float(ndtri(1 - p))
    return 2, p, lambda rep: lambda z, ids: (z[:, 0] + z[:, 1] + sigma * noise(rep, ids)) / b


def distracted(p: float, distractor: float):
    """``z1 + z2 > b``, scored as the root sum of squares of ``(z1 + z2)_+ / b`` and a noise term
    ``distractor |e|`` that never fails (the simulator's noisy score), below 1 unless it fails."""
    b = math.sqrt(2) * float(ndtri(1 - p))

    def make(rep):
        def score(z, ids):
            r = np.hypot(np.maximum(z[:, 0] + z[:, 1], 0) / b, distractor * noise(rep, ids))
            fail = z[:, 0] + z[:, 1] > b
            return np.where(fail, np.maximum(r, 1.0), np.minimum(r, rare.ALMOST))

        return score

    return 2, p, make


def noisy_two(p: float):
    """2-D, failure when ``z1 > b1`` and a coin of probability ``ndtr(2 (z1 - b1))`` ... : a
    noisy indicator in two regions: ``max(z1, -z2) + 0.5 e > b``."""
    sig = 0.5
    # P = 1 - P(z1 + s e <= b) P(-z2 + s e' <= b) (independent): each term 1 - ndtr(b / sqrt(1 + s^2))
    b = math.sqrt(1 + sig**2) * float(ndtri(1 - (1 - math.sqrt(1 - p))))
    q = 1 - float(ndtr(b / math.sqrt(1 + sig**2)))
    truth = 1 - (1 - q) ** 2

    def make(rep):
        def score(z, ids):
            e1 = noise(rep, ids)
            e2 = noise(rep + 500_000, ids)
            return np.maximum(z[:, 0] + sig * e1, -z[:, 1] + sig * e2) / b

        return score

    return 2, truth, make


def opposite(p: float, share: float):
    """2-D, ``z1 > b_a`` (share ``share`` of p) or ``z1 < -b_b``: two regions on opposite sides
    of one axis (added after the validation case ``two_regions`` missed, to reproduce its failure
    on a case that is not it: a proposal that collapsed on one region before any failure)."""
    b_a, b_b = float(-ndtri(share * p)), float(-ndtri((1 - share) * p))
    truth = float(ndtr(-b_a) + ndtr(-b_b))
    return 2, truth, lambda rep: lambda z, ids: np.maximum(z[:, 0] / b_a, -z[:, 0] / b_b)


CASES = {
    "half-space 2-D 1e-4": (half_space, (1e-4,), 20000),
    "half-space 2-D 2e-3": (half_space, (2e-3,), 5000),
    "linear 5-D 1e-4": (linear5, (1e-4,), 20000),
    "two regions 3-D 60/40 5e-4": (two_regions, (5e-4, 0.6), 20000),
    "two regions 3-D 60/40 2e-3": (two_regions, (2e-3, 0.6), 5000),
    "two regions 3-D 75/25 1e-4": (two_regions, (1e-4, 0.75), 20000),
    "opposite 2-D 80/20 2e-4": (opposite, (2e-4, 0.8), 20000),
    "noisy 2-D sigma 1 2e-3": (noisy, (2e-3, 1.0), 5000),
    "noisy two regions 2-D 2e-4": (noisy_two, (2e-4,), 20000),
    "distracted 2-D 0.6 2e-4": (distracted, (2e-4, 0.6), 20000),
}


def run_case(name: str, reps: int, method: str, settings: dict) -> dict:
    maker, args, budget = CASES[name]
    d, truth, make = maker(*args)
    t0 = time.perf_counter()
    est = []
    for rep in range(reps):
        rec = rare.Recorder(make(rep), d)
        est.append(
            rare.estimate(method, rec, rare.Draws(rep, 4242), budget=budget, target_cov=0.15, **settings)
        )
    ps = np.array([e.p for e in est])
    cover = np.array([e.ci_low <= truth <= e.ci_high for e in est])
    trusted = np.array([not e.reasons for e in est])
    flights = np.array([e.flights for e in est])
    row = {
        "case": name,
        "method": method,
        "settings": settings,
        "p_true": truth,
        "budget": budget,
        "reps": reps,
        "coverage": float(np.mean(cover)),
        "mean_over_true": float(np.mean(ps) / truth),
        "empirical_cov": float(np.std(ps, ddof=1) / np.mean(ps)) if np.mean(ps) > 0 else math.inf,
        "within_30": float(np.mean(np.abs(ps / truth - 1) <= 0.3)),
        "median_flights": float(np.median(flights)),
        "max_flights": int(np.max(flights)),
        "trusted": float(np.mean(trusted)),
        "coverage_trusted": float(np.mean(cover[trusted])) if trusted.any() else math.nan,
        "confident_misses": int(np.sum(trusted & ~cover)),
        "seconds": round(time.perf_counter() - t0, 1),
    }
    print(
        f"{name:30s} {method}: cover {row['coverage']:.3f} mean/p {row['mean_over_true']:.3f} "
        f"cov {row['empirical_cov']:.3f} w30 {row['within_30']:.2f} flights {row['median_flights']:.0f} "
        f"(max {row['max_flights']}) trusted {row['trusted']:.2f} (cover {row['coverage_trusted']:.3f}) "
        f"{row['seconds']} s",
        flush=True,
    )
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--reps", type=int, default=200)
    ap.add_argument("--cases", nargs="+", default=list(CASES))
    ap.add_argument("--method", default="mixture")
    ap.add_argument("--set", nargs="*", default=[], help="KEY=VALUE settings of the method (Python literals)")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "rare_mixture_dev.json"))
    ap.add_argument("--no-save", action="store_true")
    args = ap.parse_args()
    settings = {k: eval(v) for k, v in (s.split("=", 1) for s in args.set)}  # noqa: S307 (a dev tool)
    rows = [run_case(c, args.reps, args.method, settings) for c in args.cases]
    if not args.no_save:
        out = Path(args.out)
        old = json.loads(out.read_text()) if out.exists() else {"rows": []}

        def key(r: dict) -> tuple:
            return r["case"], r["method"], json.dumps(r["settings"], sort_keys=True)

        new = {key(x) for x in rows}
        keep = [r for r in old["rows"] if key(r) not in new]
        out.write_text(json.dumps({"rows": keep + rows}, indent=1) + "\n")


if __name__ == "__main__":
    main()
