"""Coverage of the margin search's 95% interval of the critical value, on known answers.

    python benchmarks/margin_ci_coverage.py [--reps 4000] [--json benchmarks/margin_ci_coverage.json]

No flights: each repetition is a synthetic point of :func:`mfsmc_jax.engine.margin.bisect` whose
``n`` seeds have per-seed critical values ``c_i`` drawn from a known distribution (seed i stable
below ``c_i``, as for a delay, or above it), so the true median ``m`` is known. The search runs as
``mfsmc-jax margin`` does (bisection of the "more than half stable" crossing on ``[0, 1]`` to
``1/64``, then :func:`~mfsmc_jax.engine.margin.median_interval`), all repetitions at once as
points of one search, and counts how often ``[critical_ci_low, critical_ci_high]`` covers ``m``.
The rule was fixed before the data were seen: the coverage must be at least the nominal
coverage of :func:`~mfsmc_jax.engine.margin.median_ci_ranks` minus 3 binomial standard errors
(``tests/test_margin.py`` reads the stored JSON and checks it). Also recorded: the mean width of
the interval and the flights it adds per point, relative to the critical value's own.

Recorded on the development machine: see ``benchmarks/margin_ci_coverage.json``.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from mfsmc_jax.engine import margin

DISTRIBUTIONS = {  # name -> (draw(rng, shape), true median); all well inside [0, 1]
    "normal(0.3, 0.05)": (lambda rng, shape: rng.normal(0.3, 0.05, shape), 0.3),
    "lognormal, median 0.2": (lambda rng, shape: 0.2 * np.exp(rng.normal(0.0, 0.4, shape)), 0.2),
    "uniform(0.4, 0.7)": (lambda rng, shape: rng.uniform(0.4, 0.7, shape), 0.55),
}
SEEDS = (6, 8, 12, 20, 32)
LO, HI, TOL = 0.0, 1.0, 1.0 / 64


def coverage(c: np.ndarray, median: float, increasing: bool) -> dict:
    """Run one search over the rows of ``c`` (reps, n) and score the intervals."""
    asked = {"n": 0}

    def evaluate(points, values):
        asked["n"] += len(points)
        t, v = c[np.asarray(points)], np.asarray(values)[:, None]
        return ((v > t) if increasing else (v < t)).mean(axis=1)

    main = margin.bisect(evaluate, len(c), LO, HI, TOL)
    n_main = asked["n"]
    low, high = margin.median_interval(evaluate, main, c.shape[1], LO, HI, TOL)
    found = main.crossing == "found"
    covered = (low <= median) & (median <= high)
    return dict(
        found=int(found.sum()),
        covered=int(covered[found].sum()),
        coverage=float(covered[found].mean()),
        mean_width=float(np.mean((high - low)[found])),
        evaluations_ratio=(asked["n"]) / n_main,  # without the cache of the real Runner
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--reps", type=int, default=4000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None, help="write the results to this JSON file")
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    rows = []
    for name, (draw, median) in DISTRIBUTIONS.items():
        for n in SEEDS:
            k, nominal = margin.median_ci_ranks(n)
            for increasing in (False, True):
                r = coverage(draw(rng, (args.reps, n)), median, increasing)
                se = math.sqrt(nominal * (1.0 - nominal) / r["found"])
                r.update(
                    distribution=name,
                    seeds=n,
                    k=k,
                    nominal=nominal,
                    increasing=increasing,
                    floor=nominal - 3.0 * se,
                    reps=args.reps,
                )
                r["passes"] = r["coverage"] >= r["floor"]
                rows.append(r)
                print(
                    f"{name:24s} n={n:2d} {'up  ' if increasing else 'down'} k={k:2d} "
                    f"nominal {nominal:.4f} coverage {r['coverage']:.4f} (floor {r['floor']:.4f}) "
                    f"width {r['mean_width']:.4f}"
                )
    ok = all(r["passes"] for r in rows)
    print("all pass" if ok else "FAILED: coverage below nominal - 3 se")
    if args.json:
        Path(args.json).write_text(
            json.dumps(dict(lo=LO, hi=HI, tol=TOL, seed=args.seed, rows=rows), indent=1) + "\n"
        )


if __name__ == "__main__":
    main()
