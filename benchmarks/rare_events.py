"""Rare-event estimators of ``mfsmc-jax estimate``: coverage of their 95% intervals and the
flights they need, on analytic limit states and on the simulator.

    python benchmarks/rare_events.py                      # analytic part (a few minutes)
    python benchmarks/rare_events.py --smooth             # importance's smooth option, analytic
    nice -n 10 python benchmarks/rare_events.py --simulator --crude-flights 20000

**Analytic** (the same code path as the flights: :func:`mfsmc_jax.analysis.rare.estimate` with
a score function): ``z1 + z2 > b``, ``z ~ N(0, I_2)``, ``P = 1 - Phi(b / sqrt 2)`` at 1e-3, 1e-5
and 1e-7, each method with the command's defaults (1,000 samples per batch / generation / level,
target c.o.v. 0.15, budget 20,000 flights; crude only at 1e-3, with a budget of 100,000) over
``--seeds`` independent seeds: the fraction of 95% intervals that cover the truth, the mean
estimate over the truth, the mean flights, the fraction of runs within +-30%, and
``flights to a 30% interval / crude's``: the mean flights over crude's ``42.7 / p`` (the flights
crude Monte Carlo needs for a 95% interval of +-30%: ``(1.96 / 0.3)^2 (1 - p) / p``).

**Simulator** (``--simulator``): ``sweeps/estimate_mass.toml`` (mass, sensor noise level and
rotor lag uncertain, every flight its own noise) for ``mfsmc_state`` with ``--duration``-second
flights: crude Monte Carlo with ``--crude-flights`` flights (the reference, run once), then
importance sampling and subset simulation at the command's defaults, with ``--set`` overrides of
their ``[estimate]`` keys (e.g. ``estimate.smooth=true``; kept per row as ``settings``); the same
for a narrower mass law (``--rare-std``, P near 1e-4). The rare case's reference is
``--truth DIR [DIR ...]``: crude estimates of the rare law, 10^6 flights each on its own
``--seed``, pooled; each made by the CLI::

    mfsmc-jax estimate sweeps/estimate_mass.toml --controller mfsmc_state --out DIR \
        --method crude --budget 1000000 --target-cov 1e-9 --seed 1 --set duration=3 \
        'sweep.random.plant.mass_scale={ normal = [1.0, 0.05], min = 0.75, max = 1.25 }' \
        estimate.batch=16384

(and, when both cases run with crude, the nominal case's crude flights reweighted to the rare
law of the mass: the laws differ in the mass only, an unbiased importance-sampling estimate).
Prints per method: estimate, interval, flights, and the efficiency ratio.

**Smooth** (``--smooth``): importance sampling adapting on the scores and on their fit
(``smooth``), on the plane, a plane with the noise a cause of failure (``z1 + z2 + 2 e > b``) and
a plane whose score's upper decile is a noise term that never fails (the simulator's case).

Every seed draws its own noise (the noisy limit states' noise from the evaluation id under the
seed's estimate-noise root, :func:`mfsmc_jax.analysis.limit_states.noise_key`).

Writes ``benchmarks/rare_events.json`` (``--out``), each section with the build digest it was made
with (``builds``); ``tests/test_estimate.py`` reads it.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
from scipy.special import ndtri

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from mfsmc_jax import runtime  # noqa: E402
from mfsmc_jax.analysis import limit_states, rare  # noqa: E402

CRUDE_30 = (1.959964 / 0.3) ** 2  # crude's flights to a +-30% interval, times p
# the sources behind each section's numbers (mfsmc_jax.runtime.build_digest)
ANALYTIC_MODULES = ("mfsmc_jax.analysis.rare", "mfsmc_jax.analysis.limit_states")
SIMULATOR_MODULES = ("mfsmc_jax.engine.estimate", "mfsmc_jax.config.estimate")
DIGEST_FILES = ("benchmarks/rare_events.py",)


def plane(p: float, key: tuple[int, int]):
    b = math.sqrt(2) * float(ndtri(1 - p))
    return lambda z, ids: (z[:, 0] + z[:, 1]) / b


def noise_of(ids: np.ndarray, key: tuple[int, int]) -> np.ndarray:
    """A standard normal per evaluation id under the replicate's noise ``key`` (a flight's noise;
    :func:`mfsmc_jax.analysis.limit_states.noise`): each seed its own noise stream."""
    return limit_states.noise(ids, key)


def noisy_plane(p: float, key: tuple[int, int], noise: float = 2.0):
    """``z1 + z2 + noise e > b``, ``P = 1 - Phi(b / sqrt(2 + noise^2)) = p``: the noise a cause."""
    b = math.sqrt(2 + noise**2) * float(ndtri(1 - p))
    return lambda z, ids: (z[:, 0] + z[:, 1] + noise * noise_of(ids, key)) / b


def distracted_plane(p: float, key: tuple[int, int], distractor: float = 0.6):
    """``z1 + z2 > b`` (``P = p``) scored like a flight: the root sum of squares of
    ``(z1 + z2)_+ / b`` and a noise term ``distractor |e|`` that never fails, below 1 unless
    the point fails (:func:`mfsmc_jax.analysis.rare.event_scores`' construction)."""
    b = math.sqrt(2) * float(ndtri(1 - p))

    def score(z: np.ndarray, ids: np.ndarray) -> np.ndarray:
        r = np.hypot(np.maximum(z[:, 0] + z[:, 1], 0) / b, distractor * noise_of(ids, key))
        fail = z[:, 0] + z[:, 1] > b
        return np.where(fail, np.maximum(r, 1.0), np.minimum(r, rare.ALMOST))

    return score


LIMIT_STATES = {"plane": plane, "noisy plane": noisy_plane, "distracted plane": distracted_plane}


def analytic(seeds: int) -> list[dict]:
    cases = [("crude", 1e-3, {"batch": 1000}, 100_000)]
    for p in (1e-3, 1e-5, 1e-7):
        cases += [("importance", p, {"n": 1000}, 20_000), ("subset", p, {"n": 1000}, 20_000)]
    return run_cases("plane", cases, seeds)


def analytic_smooth(seeds: int) -> list[dict]:
    """``importance`` adapting on the smoothed score against adapting on the scores, on the
    plane, the noisy plane and the distracted plane; and ``smooth`` with ``min_ess = 100``,
    ``min_std = 1.5`` (the settings of the simulator's rare case)."""
    rows = []
    for state, p in (("plane", 1e-5), ("noisy plane", 1e-3), ("distracted plane", 1e-4)):
        cases = [("importance", p, {"n": 1000, "smooth": sm}, 20_000) for sm in (False, True)]
        cases.append(("importance", p, {"n": 1000, "smooth": True, "min_ess": 100.0, "min_std": 1.5}, 20_000))
        rows += run_cases(state, cases, seeds)
    return rows


def run_cases(state: str, cases: list, seeds: int) -> list[dict]:
    rows = []
    for method, p, settings, budget in cases:
        started = time.perf_counter()
        est = []
        for seed in range(seeds):
            rec = rare.Recorder(LIMIT_STATES[state](p, limit_states.noise_key(seed)), 2)
            est.append(
                rare.estimate(method, rec, rare.Draws(seed, 2026), budget=budget, target_cov=0.15, **settings)
            )
        ps = np.array([e.p for e in est])
        no_estimate = int(np.sum(np.isnan(ps)))  # subset runs that never reached the failure level
        ps = ps[~np.isnan(ps)]
        flights = np.array([e.flights for e in est])
        row = {
            "method": method,
            "limit_state": state,
            "smooth": bool(settings.get("smooth", False)),
            "min_ess": float(settings.get("min_ess", 30.0)),
            "min_std": float(settings.get("min_std", 1.0)),
            "p_true": p,
            "seeds": seeds,
            "coverage": float(np.mean([e.ci_low <= p <= e.ci_high for e in est])),
            "trustworthy": float(np.mean([e.trustworthy for e in est])),
            "no_estimate": no_estimate,
            "mean_over_true": float(np.mean(ps) / p),
            "empirical_cov": float(np.std(ps, ddof=1) / np.mean(ps)),
            "mean_estimated_cov": float(np.mean([e.cov for e in est])),
            "within_30": float(np.mean(np.abs(ps / p - 1) <= 0.3)),
            "mean_half_width": float(np.mean([e.half_width() for e in est])),
            "mean_flights": float(np.mean(flights)),
            "max_flights": int(np.max(flights)),
            "ratio_to_crude": float(np.mean(flights) / (CRUDE_30 * (1 - p) / p)),
            "seconds": round(time.perf_counter() - started, 1),
        }
        rows.append(row)
        print(
            f"{state} {method:10s}{' smooth' if row['smooth'] else ''} min_ess {row['min_ess']:g} "
            f"min_std {row['min_std']:g} p={p:.0e}: coverage {row['coverage']:.3f}, mean/p {row['mean_over_true']:.3f}, "
            f"c.o.v. {row['empirical_cov']:.3f} (estimated {row['mean_estimated_cov']:.3f}), within 30% "
            f"{row['within_30']:.2f}, flights {row['mean_flights']:.0f} (max {row['max_flights']}), "
            f"trustworthy {row['trustworthy']:.2f}, "
            f"flights to a 30% interval / crude's {row['ratio_to_crude']:.4f}",
            flush=True,
        )
    return rows


def simulator(args, saved: list[dict], save) -> list[dict]:
    from mfsmc_jax.config.estimate import load_estimate
    from mfsmc_jax.engine import estimate as engine
    from mfsmc_jax.engine import parallel
    from mfsmc_jax.runtime import enable_compilation_cache

    parallel.use_cpu_devices()
    enable_compilation_cache()
    import jax

    n_dev = len(jax.local_devices())
    config = ROOT / "sweeps" / "estimate_mass.toml"
    base = [f"duration={args.duration}"]
    rare_law = [
        f"sweep.random.plant.mass_scale={{ normal = [1.0, {args.rare_std}], min = 0.75, max = 1.25 }}"
    ]
    plan = [
        ("nominal", base, args.crude_flights, 5000),
        ("rare", base + rare_law, args.rare_crude_flights, 20000),
    ]
    plan = [c for c in plan if c[0] in args.cases]
    nominal_flights = None
    extra = tuple(args.set)
    seeds = [args.seed + k for k in range(args.repeat)]
    redo = {
        (c, m, extra if m != "crude" else (), s if m != "crude" else args.seed)
        for c in args.cases
        for m in args.methods
        for s in seeds
    }
    if {"nominal", "rare"} <= set(args.cases) and "crude" in args.methods:
        redo |= {("rare", "crude reweighted", (), args.seed)}

    def key(r: dict) -> tuple:
        return (r["case"], r["method"], tuple(r.get("settings", ())), r.get("seed", 0))

    rows = [r for r in saved if key(r) not in redo]
    for case, overrides, crude_n, budget in plan:
        reference = None
        if case == "rare" and args.truth:
            reference = truth_row([Path(t) for t in args.truth])
            rows = [r for r in rows if r["method"] != "crude ground truth"] + [reference]
            save(rows)
            print(
                f"rare     crude ({reference['flights']} flights, --truth): p = {reference['p']:.4g} "
                f"[{reference['ci_low']:.4g}, {reference['ci_high']:.4g}] (+-{100 * reference['half_width']:.0f}%)",
                flush=True,
            )
        runs = [(m, seed) for m in args.methods for seed in (seeds if m != "crude" else [args.seed])]
        for method, seed in runs:
            if method == "crude" and not crude_n:
                continue
            b = crude_n if method == "crude" else budget
            target = 1e-9 if method == "crude" else 0.15
            more = [] if method == "crude" else list(args.set)
            job = load_estimate(config, args.controller, method, b, target, seed, overrides + more)
            started = time.perf_counter()
            run = engine.run(job, None, n_dev)
            if case == "nominal" and method == "crude":
                nominal_flights = (job, run.flights)
            e = run.estimate
            assert e is not None
            row = {
                "case": case,
                "method": method,
                "settings": more,
                "seed": seed,
                "controller": args.controller,
                "duration": args.duration,
                "p": e.p,
                "ci_low": e.ci_low,
                "ci_high": e.ci_high,
                "cov": e.cov,
                "half_width": e.half_width(),
                "flights": e.flights,
                "ratio_to_crude": e.flights / (CRUDE_30 * (1 - e.p) / e.p) if e.p > 0 else math.nan,
                "seconds": round(time.perf_counter() - started, 1),
                "info": {
                    k: v
                    for k, v in e.info.items()
                    if k
                    in (
                        "ess",
                        "failures",
                        "runs",
                        "levels",
                        "adapt_flights",
                        "run_p",
                        "run_cov",
                        "proposal_mean",
                        "proposal_std",
                    )
                },
            }
            if method == "crude":
                reference = row
            elif reference is not None:
                row["crude_within_interval"] = bool(e.ci_low <= reference["p"] <= e.ci_high)
                row["log_ratio_sigmas"] = abs(math.log(e.p / reference["p"])) / math.hypot(
                    e.cov, reference["cov"]
                )
            rows.append(row)
            save(rows)
            print(
                f"{case:8s} {method:10s}: p = {e.p:.4g} [{e.ci_low:.4g}, {e.ci_high:.4g}] (+-{100 * e.half_width():.0f}%), "
                f"{e.flights} flights, flights to a 30% interval / crude's {row['ratio_to_crude']:.3f}, {row['seconds']} s",
                flush=True,
            )
        if case == "rare" and nominal_flights is not None:
            row = reweighted(
                nominal_flights, load_estimate(config, args.controller, "crude", 2, 1.0, 0, overrides)
            )
            rows.append(row)
            save(rows)
            print(
                f"rare     crude reweighted from the nominal crude flights: p = {row['p']:.4g} "
                f"[{row['ci_low']:.4g}, {row['ci_high']:.4g}] (+-{100 * row['half_width']:.0f}%)",
                flush=True,
            )
    return rows


def truth_row(folders: list[Path]) -> dict:
    """The rare case's ground truth: the crude runs of the rare law (``estimate.json`` of each
    folder, made by the CLI as in the module docstring, each its own ``--seed``) pooled: their
    failures over their flights, with the exact (Clopper-Pearson) 95% interval."""
    runs = [json.loads((f / "estimate.json").read_text()) for f in folders]
    assert all(e["method"] == "crude" for e in runs), "--truth takes crude estimates only"
    n = sum(int(e["flights"]) for e in runs)
    k = sum(int(e["failures"]) for e in runs)
    p = k / n
    lo, hi = rare.clopper_pearson(k, n)
    return {
        "case": "rare",
        "method": "crude ground truth",
        "settings": [],
        "p": p,
        "ci_low": lo,
        "ci_high": hi,
        "cov": rare.binomial_cov(k, n),
        "half_width": max(p - lo, hi - p) / p if p > 0 else math.inf,
        "flights": n,
        "failures": k,
        "runs": [
            {"flights": int(e["flights"]), "failures": int(e["failures"]), "p": e["p_fail"]} for e in runs
        ],
    }


def reweighted(nominal, rare_job) -> dict:
    """The rare case's P from the nominal case's crude flights: the two laws differ in the mass
    only, so ``mean(1{failed} f_rare(m) / f_nominal(m))`` over the nominal flights is an unbiased
    importance-sampling estimate of the rare case's P (normal 95% interval from the weights)."""
    from scipy.stats import truncnorm

    job, flights = nominal

    def pdf(axis, m):
        (mu, sd), lo, hi = axis.args, axis.lo, axis.hi
        return truncnorm.pdf(m, (lo - mu) / sd, (hi - mu) / sd, loc=mu, scale=sd)

    path = "plant.mass_scale"
    a_nom = next(a for a in job.sweep.random if a.path == path)
    a_rare = next(a for a in rare_job.sweep.random if a.path == path)
    m = flights[path].to_numpy(float)
    y = flights["failed"].to_numpy(bool) * pdf(a_rare, m) / pdf(a_nom, m)
    p = float(np.mean(y))
    se = float(np.std(y, ddof=1) / math.sqrt(len(y)))
    return {
        "case": "rare",
        "method": "crude reweighted",
        "p": p,
        "ci_low": max(0.0, p - 1.96 * se),
        "ci_high": p + 1.96 * se,
        "cov": se / p if p > 0 else math.inf,
        "half_width": 1.96 * se / p if p > 0 else math.inf,
        "flights": int(len(y)),
        "failures": int(flights["failed"].sum()),
        "ess": float(np.sum(y) ** 2 / np.sum(y * y)) if p > 0 else 0.0,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=200)
    ap.add_argument("--simulator", action="store_true")
    ap.add_argument("--smooth", action="store_true", help="the analytic runs of importance's smooth option")
    ap.add_argument("--controller", default="mfsmc_state")
    ap.add_argument("--duration", type=float, default=3.0)
    ap.add_argument("--crude-flights", type=int, default=20000)
    ap.add_argument("--rare-std", type=float, default=0.05)
    ap.add_argument("--rare-crude-flights", type=int, default=0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--methods", nargs="+", default=["crude", "importance", "subset"])
    ap.add_argument("--cases", nargs="+", default=["nominal", "rare"], choices=["nominal", "rare"])
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "rare_events.json"))
    ap.add_argument(
        "--set", nargs="+", default=[], metavar="KEY=VALUE", help="overrides for importance and subset"
    )
    ap.add_argument("--repeat", type=int, default=1, help="importance and subset runs, seeds --seed ...")
    ap.add_argument(
        "--truth", nargs="+", default=[], help="folders of the rare law's crude estimates (pooled)"
    )
    args = ap.parse_args()
    out = Path(args.out)
    record = json.loads(out.read_text()) if out.exists() else {}
    if args.simulator:

        def save(rows: list[dict]) -> None:
            record["simulator"] = rows
            out.write_text(json.dumps(record, indent=1) + "\n")

        record["simulator"] = simulator(args, record.get("simulator", []), save)
        section, modules = "simulator", SIMULATOR_MODULES
    elif args.smooth:
        record["analytic_smooth"] = analytic_smooth(args.seeds)
        section, modules = "analytic_smooth", ANALYTIC_MODULES
    else:
        record["analytic"] = analytic(args.seeds)
        section, modules = "analytic", ANALYTIC_MODULES
    # the build digest each section was made with (tests/test_estimate.py compares it with theirs)
    record.setdefault("builds", {})[section] = runtime.build_stamp(modules, DIGEST_FILES)
    out.write_text(json.dumps(record, indent=1) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
