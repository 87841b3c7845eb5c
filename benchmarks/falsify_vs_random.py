"""Falsification benchmark: CMA-ES (``mfsmc-jax falsify``) against plain random sampling.

Both methods search the same box at the same budget, in the same batches (one generation of
``population`` candidates per batch), with ``stop_at_unstable``; a trial is one search with its own
optimiser seed (the flights' noise is the config's, common to all trials). Reported, as
falsification competitions report: the falsification rate (the fraction of trials that found an
unstable flight) and the median number of flights to the first unstable flight over the trials
that found one (counted in batch order, :mod:`mfsmc_jax.engine.falsify`).

    python benchmarks/falsify_vs_random.py [--config sweeps/falsify_pid_delay.toml] [--trials 10]
        [--budget 48] [--controller pid] [--set KEY=VALUE ...] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time


def trial_stats(runs) -> dict:
    found = [r.first_unstable["flights"] for r in runs if r.first_unstable is not None]
    return {
        "trials": len(runs),
        "falsified": len(found),
        "rate": len(found) / len(runs),
        "median_flights_to_unstable": statistics.median(found) if found else None,
        "flights_to_unstable": found,
        "mean_flights_used": statistics.mean(r.flights_used for r in runs),
        "worst_costs": [round(r.worst["cost"], 6) for r in runs],
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="sweeps/falsify_pid_delay.toml")
    ap.add_argument("--controller", default="pid")
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--budget", type=int, default=48)
    ap.add_argument("--devices", type=int, default=None)
    ap.add_argument("--set", dest="overrides", nargs="*", default=[])
    ap.add_argument("--json", default=None, help="write the figures to this JSON file")
    args = ap.parse_args(argv)

    from mfsmc_jax.engine.parallel import use_cpu_devices

    use_cpu_devices(args.devices)
    import jax

    from mfsmc_jax.config.falsify import load_falsify
    from mfsmc_jax.engine import falsify as eng

    n_devices = args.devices or len(jax.local_devices())
    overrides = [*args.overrides, "falsify.stop_at_unstable=true"]
    out: dict = {"config": args.config, "controller": args.controller, "budget": args.budget, "methods": {}}
    started = time.perf_counter()
    for method in eng.METHODS:
        runs = []
        for seed in range(args.trials):
            f = load_falsify(args.config, args.controller, args.budget, seed, overrides)
            runs.append(eng.run(f, n_devices=n_devices, method=method))
        out["methods"][method] = trial_stats(runs)
        s = out["methods"][method]
        print(
            f"{method:>7}: falsified {s['falsified']}/{s['trials']} trials (rate {s['rate']:.2f}), "
            f"median flights to the first unstable flight {s['median_flights_to_unstable']}, "
            f"flights to it {s['flights_to_unstable']}",
            flush=True,
        )
    f = load_falsify(args.config, args.controller, args.budget, 0, overrides)
    out["box"] = {p: [lo, hi] for p, lo, hi in zip(f.paths, f.lo, f.hi)}
    out["population"], out["objective"] = f.population, f.objective
    out["seconds"] = round(time.perf_counter() - started, 1)
    out["devices"] = f"{n_devices} x {jax.local_devices()[0].platform}"
    print(
        f"{args.trials} trials per method, budget {args.budget} flights, box {out['box']}, "
        f"population {f.population}, objective {f.objective}: {out['seconds']} s on {out['devices']}"
    )
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(out, fh, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
