"""The estimators of ``mfsmc-jax estimate`` on analytic limit states with exact probabilities:
coverage of their 95% intervals, mean over the truth, flights, over many replicates.

    nice -n 10 python benchmarks/reliability_validation.py              # every method and case
    python benchmarks/reliability_validation.py --methods subset --cases parabola noisy
    python benchmarks/reliability_validation.py --references            # OpenTURNS on the cases

**Cases** (:mod:`mfsmc_jax.analysis.limit_states`, exact truths): the 2-D half-space at 1e-3,
1e-5 and 1e-7, a parabola (curved), two disjoint regions holding 70% and 30% of P, Au & Beck's
four-branch series system, a linear limit state in 10 and in 50 dimensions, and a limit state
whose indicator is random given ``z`` (the noise from the evaluation id, as a flight's).

**Methods**: every method of :func:`mfsmc_jax.analysis.rare.estimate`, each with the command's
defaults (``mfsmc_jax.config.estimate``: budget, target c.o.v., every ``[estimate]`` key; the
default method's row first), recorded per row as ``settings``.

**Replicates**: ``--replicates`` (200) per (method, case); replicate ``s`` draws the sampler's
numbers from the probability root of seed ``s`` and its noise from the estimate-noise root of seed
``s`` (:func:`~mfsmc_jax.analysis.limit_states.noise_key`), as ``mfsmc-jax estimate --seed s``
does: each replicate has its own noise stream.

**Pass rules** (fixed before any result was produced, in the commit that added this file): a
row passes when its coverage is within 3 binomial standard errors of 0.95
(:func:`~mfsmc_jax.analysis.limit_states.coverage_band`: [0.904, 0.996] at 200 replicates) AND
its mean estimate is within 10% of the truth. A row that misses is a known miss, stated in
``docs/reliability.md`` and a strict xfail in ``tests/test_reliability_validation.py``.

Writes ``benchmarks/reliability_validation.json`` (``--out``), each row with the build digest of
the code that made it (:func:`mfsmc_jax.runtime.build_stamp` of :data:`DIGEST_MODULES` and this
file); rows of
other (method, case) pairs already stored are kept.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from mfsmc_jax import runtime, streams  # noqa: E402
from mfsmc_jax.analysis import limit_states, rare  # noqa: E402

DIGEST_MODULES = ("mfsmc_jax.analysis.rare", "mfsmc_jax.analysis.limit_states")
DIGEST_FILES = ("benchmarks/reliability_validation.py",)
TABLE = {"sweep": {"random": {"plant.mass_scale": {"uniform": [0.9, 1.1]}}}}  # no [estimate] table


def command_defaults(method: str | None) -> dict[str, Any]:
    """The command's defaults for ``method`` (None: the default method): ``{"method", "budget",
    "target_cov", "settings"}`` (the keyword settings of :func:`rare.estimate`)."""
    from mfsmc_jax.config.estimate import estimate_from_table

    job = estimate_from_table(TABLE, "pid", method)
    return {
        "method": job.method,
        "budget": job.budget,
        "target_cov": job.target_cov,
        "settings": job.method_settings(),
    }


def replicate(method: str, case: limit_states.Case, seed: int, defaults: dict[str, Any]) -> rare.Estimate:
    """One estimate of ``case`` by ``method`` at the command's defaults, as ``--seed seed``."""
    rec = rare.Recorder(case.make(limit_states.noise_key(seed)), case.d)
    draws = rare.Draws(*(int(w) for w in streams.root_data(seed, streams.PROBABILITY)))
    return rare.estimate(
        method,
        rec,
        draws,
        budget=defaults["budget"],
        target_cov=defaults["target_cov"],
        **defaults["settings"],
    )


def run_row(method: str, case: limit_states.Case, replicates: int) -> dict[str, Any]:
    defaults = command_defaults(method)
    started = time.process_time()
    est = [replicate(method, case, seed, defaults) for seed in range(replicates)]
    seconds = time.process_time() - started
    p = case.truth
    ps = np.array([e.p for e in est])
    flights = np.array([e.flights for e in est])
    covered = np.array([e.ci_low <= p <= e.ci_high for e in est])
    lo, hi = limit_states.coverage_band(replicates)
    coverage = float(np.mean(covered))
    # a replicate with no estimate (p NaN: its interval only bounds P) makes the mean NaN, a miss
    mean_over_true = float(np.mean(ps) / p)
    has = np.isfinite(ps)
    trust = [getattr(e, "trustworthy", None) for e in est]
    covs = np.array([e.cov for e in est])
    row = {
        "method": method,
        "case": case.name,
        "d": case.d,
        "p_true": p,
        "replicates": replicates,
        "coverage": coverage,
        "coverage_band": [lo, hi],
        "mean_over_true": mean_over_true,
        "passes_coverage": bool(lo <= coverage <= hi),
        "passes_mean": bool(abs(mean_over_true - 1) <= limit_states.MEAN_TOLERANCE),
        "no_estimate": int(np.sum(~has)),
        "mean_over_true_of_estimates": float(np.mean(ps[has]) / p) if has.any() else math.nan,
        "empirical_cov": float(np.std(ps[has], ddof=1) / np.mean(ps[has]))
        if has.sum() > 1 and np.mean(ps[has]) > 0
        else math.inf,
        "median_estimated_cov": float(np.median(covs)),
        "zero_estimates": int(np.sum(ps == 0)),
        "median_flights": float(np.median(flights)),
        "mean_flights": float(np.mean(flights)),
        "max_flights": int(np.max(flights)),
        "untrustworthy": None if trust[0] is None else float(np.mean([not t for t in trust])),
        "covered_when_trusted": None
        if trust[0] is None or not any(trust)
        else float(np.mean(covered[np.array(trust, dtype=bool)])),
        "budget": defaults["budget"],
        "target_cov": defaults["target_cov"],
        "settings": defaults["settings"],
        "cpu_seconds": round(seconds, 1),
        "build": runtime.build_stamp(DIGEST_MODULES, DIGEST_FILES),
    }
    row["passes"] = row["passes_coverage"] and row["passes_mean"]
    return row


def fmt(row: dict[str, Any]) -> str:
    trust = "" if row["untrustworthy"] is None else f", untrustworthy {row['untrustworthy']:.2f}"
    return (
        f"{row['method']:11s} {row['case']:12s} p={row['p_true']:.3g}: coverage {row['coverage']:.3f} "
        f"[{row['coverage_band'][0]:.3f}, {row['coverage_band'][1]:.3f}], mean/p {row['mean_over_true']:.3f}, "
        f"c.o.v. {row['empirical_cov']:.3f} (est. median {row['median_estimated_cov']:.3f}), median flights "
        f"{row['median_flights']:.0f}{trust}, {row['cpu_seconds']} s {'PASS' if row['passes'] else 'MISS'}"
    )


def references(cases: list[limit_states.Case], replicates: int) -> list[dict[str, Any]]:
    """OpenTURNS (``pip install -e '.[bench]'``) on the same cases, an independent reference of
    the truths and of the methods: FORM and SORM (Breitung) from AbdoRackwitz's design point, and
    ``replicates`` runs of its subset sampling (1,000 per level, ``p0 = 0.1``) and of its
    standard-space cross-entropy importance sampling (1,000 per level, quantile 0.1), each run
    seeded by its replicate number: their 95% intervals' coverage (``p -+ length / 2``,
    OpenTURNS' normal interval), mean over the truth, and median calls of the limit state. The
    noisy case is given to OpenTURNS as its deterministic equivalent in ``d + 1`` dimensions (the
    noise an input: ``z1 + z2 + e >= b``, the same P)."""
    import openturns as ot

    ot.Log.Show(0)  # no deprecation warnings on stdout
    out = []
    for case in cases:
        d = case.d + (1 if case.expanded is not None else 0)
        score = case.expanded or case.make((0, 0))
        calls = [0]

        def margin(x, score=score, calls=calls):
            z = np.asarray(x, dtype=np.float64)
            calls[0] += len(z)
            return (1.0 - score(z, np.zeros(len(z), dtype=np.int64)))[:, None]

        g = ot.PythonFunction(d, 1, func_sample=margin)
        dist = ot.Normal(d)
        event = ot.ThresholdEvent(ot.CompositeRandomVector(g, ot.RandomVector(dist)), ot.LessOrEqual(), 0.0)
        row: dict[str, Any] = {"case": case.name, "p_true": case.truth, "d": d}
        for name, algo_type in (("FORM", ot.FORM), ("SORM", ot.SORM)):
            solver = ot.AbdoRackwitz()
            solver.setStartingPoint([0.1] * d)
            calls[0] = 0
            algo = algo_type(solver, event)
            algo.run()
            res = algo.getResult()
            p = res.getEventProbability() if name == "FORM" else res.getEventProbabilityBreitung()
            row[name] = {"p": float(p), "over_true": float(p) / case.truth, "calls": calls[0]}
        for name in ("subset", "cross_entropy"):
            ps, covered, flights, errors = [], [], [], []
            for seed in range(replicates):
                ot.RandomGenerator.SetSeed(seed)
                calls[0] = 0
                if name == "subset":
                    algo = ot.SubsetSampling(event)
                    algo.setMaximumOuterSampling(1)
                    algo.setBlockSize(1000)
                    algo.setConditionalProbability(0.1)
                else:
                    algo = ot.StandardSpaceCrossEntropyImportanceSampling(event, 0.1)
                    algo.setMaximumOuterSampling(1000)
                try:
                    algo.run()
                except (TypeError, RuntimeError) as error:  # OpenTURNS' own failures, counted
                    errors.append(str(error).splitlines()[0])
                    continue
                res = algo.getResult()
                p = float(res.getProbabilityEstimate())
                half = float(res.getConfidenceLength(0.95)) / 2
                ps.append(p)
                covered.append(p - half <= case.truth <= p + half)
                flights.append(calls[0])
            row[name] = {
                "replicates": replicates,
                "errors": len(errors),
                "first_error": errors[0] if errors else None,
                "coverage": float(np.mean(covered)),
                "mean_over_true": float(np.mean(ps) / case.truth),
                "empirical_cov": float(np.std(ps, ddof=1) / np.mean(ps)) if np.mean(ps) > 0 else math.inf,
                "median_calls": float(np.median(flights)),
            }
        print(
            f"{case.name:12s} FORM {row['FORM']['over_true']:.3f} SORM {row['SORM']['over_true']:.3f} "
            + " ".join(
                f"{k}: coverage {row[k]['coverage']:.3f} mean/p {row[k]['mean_over_true']:.3f} "
                f"calls {row[k]['median_calls']:.0f}"
                for k in ("subset", "cross_entropy")
            ),
            flush=True,
        )
        out.append(row)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--replicates", type=int, default=limit_states.REPLICATES)
    ap.add_argument("--methods", nargs="+", default=None, help="default: every method")
    ap.add_argument("--cases", nargs="+", default=None, choices=list(limit_states.cases()))
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "reliability_validation.json")
    ap.add_argument("--references", action="store_true", help="OpenTURNS on the cases (no rows run)")
    args = ap.parse_args()
    record = json.loads(args.out.read_text()) if args.out.exists() else {}
    cases = limit_states.cases()
    record["rules"] = {
        "nominal": limit_states.NOMINAL,
        "sigmas": limit_states.SIGMAS,
        "mean_tolerance": limit_states.MEAN_TOLERANCE,
        "replicates": args.replicates,
    }
    record["cases"] = {c.name: {"d": c.d, "truth": c.truth, "text": c.text} for c in cases.values()}
    record["default_method"] = command_defaults(None)["method"]
    if args.references:
        names = args.cases or list(cases)
        done = {r["case"]: r for r in record.get("references", [])}
        done.update({r["case"]: r for r in references([cases[n] for n in names], args.replicates)})
        record["references"] = [done[n] for n in cases if n in done]
        record["references_build"] = {
            **runtime.build_stamp(("mfsmc_jax.analysis.limit_states",), DIGEST_FILES),
            "openturns": __import__("openturns").__version__,
        }
        args.out.write_text(json.dumps(record, indent=1) + "\n")
        print(f"wrote {args.out}")
        return
    default = record["default_method"]
    methods = args.methods or [default] + [m for m in rare.METHODS if m != default]
    rows = {(r["method"], r["case"]): r for r in record.get("rows", [])}
    for method in methods:
        for name in args.cases or list(cases):
            row = run_row(method, cases[name], args.replicates)
            print(fmt(row), flush=True)
            rows[(method, name)] = row
            record["rows"] = list(rows.values())
            args.out.write_text(json.dumps(record, indent=1) + "\n")
    args.out.write_text(json.dumps(record, indent=1) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
