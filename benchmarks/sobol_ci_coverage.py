"""Coverage of ``mfsmc-jax sensitivity``'s 95% bootstrap intervals, on the Ishigami function.

    python benchmarks/sobol_ci_coverage.py [--reps 100] [--json benchmarks/sobol_ci_coverage.json]

No flights: each repetition builds the design of ``n`` rows with its own seed (another scrambling
of the Sobol' points, :func:`mfsmc_jax.engine.sensitivity.design_table`), evaluates Ishigami
(``a = 7``, ``b = 0.1``, inputs uniform on ``[-pi, pi]``) on it and computes the indices and their
intervals as the command does (:func:`~mfsmc_jax.engine.sensitivity.sobol_indices`), then counts
how often each interval covers the analytic index (``S1 = 0.3139, 0.4424, 0``,
``ST = 0.5576, 0.4424, 0.2437``). The rule was fixed before the data were seen: every index's
coverage at least ``0.95 - 3 sqrt(0.95 x 0.05 / reps)`` (``tests/test_sensitivity.py`` reads the
stored JSON and checks it). Also recorded: the mean width of each interval and the mean error.

Recorded on the development machine: see ``benchmarks/sobol_ci_coverage.json``.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from mfsmc_jax.config.sweep import Axis
from mfsmc_jax.engine import sensitivity as es

TRUE = {"S1": (0.3139, 0.4424, 0.0), "ST": (0.5576, 0.4424, 0.2437)}
ROWS = (256, 1024)
NAMES = ("x1", "x2", "x3")


def ishigami(design) -> np.ndarray:
    x1, x2, x3 = (design[n].to_numpy() for n in NAMES)
    return np.sin(x1) + 7.0 * np.sin(x2) ** 2 + 0.1 * x3**4 * np.sin(x1)


def run(n: int, reps: int) -> list[dict]:
    axes = [
        Axis(name, "random", dist="uniform", args=(-math.pi, math.pi), lo=-math.pi, hi=math.pi)
        for name in NAMES
    ]
    hits = {(k, i): [] for k in TRUE for i in range(3)}
    widths, errors = {key: [] for key in hits}, {key: [] for key in hits}
    for seed in range(reps):
        design = es.design_table(axes, n, seed)
        table = es.sobol_indices(design, {"y": ishigami(design)}, (*NAMES, es.NOISE_INPUT), seed).table
        for (k, i), got in hits.items():
            r = table.iloc[i]
            truth = TRUE[k][i]
            got.append(bool(r[f"{k}_lo"] <= truth <= r[f"{k}_hi"]))
            widths[(k, i)].append(float(r[f"{k}_hi"] - r[f"{k}_lo"]))
            errors[(k, i)].append(float(r[k] - truth))
    floor = 0.95 - 3.0 * math.sqrt(0.95 * 0.05 / reps)
    rows = []
    for (k, i), got in hits.items():
        cov = float(np.mean(got))
        rows.append(
            dict(
                rows=n,
                index=k,
                input=NAMES[i],
                truth=TRUE[k][i],
                coverage=cov,
                mean_width=float(np.mean(widths[(k, i)])),
                mean_error=float(np.mean(errors[(k, i)])),
                rms_error=float(np.sqrt(np.mean(np.square(errors[(k, i)])))),
                reps=reps,
                floor=floor,
                passes=cov >= floor,
            )
        )
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=100)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    rows = [r for n in ROWS for r in run(n, args.reps)]
    print(f"{'rows':>5} {'index':>5} {'input':>5} {'truth':>7} {'coverage':>8} {'width':>7} {'rms err':>8}")
    for r in rows:
        print(
            f"{r['rows']:5d} {r['index']:>5} {r['input']:>5} {r['truth']:7.4f} {r['coverage']:8.3f} "
            f"{r['mean_width']:7.3f} {r['rms_error']:8.4f}{'' if r['passes'] else '  BELOW FLOOR'}"
        )
    if args.json:
        from mfsmc_jax.runtime import build_stamp  # the digest tests/test_sensitivity.py checks

        stamp = build_stamp(("mfsmc_jax.engine.sensitivity",), ("benchmarks/sobol_ci_coverage.py",))
        args.json.write_text(json.dumps({"build": stamp, "rows": rows}, indent=1) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
